//! Alive counters and checksums of input messages, and the fault state they drive.
//!
//! As openpilot's CAN parser does it: each frame of a checked message has its checksum
//! recomputed and its counter compared with the last one. A bad frame is rejected (its values
//! are not used). After `max_bad` bad frames in a row the message is faulted, and the output
//! says "fault" until `recover_good` good frames in a row have come.

use crate::can::dbc::{MessageDef, SignalDef};
use crate::config::{ChecksumAlgorithm, MessageCheck};

use super::e2e::crc8_j1850_parts;

/// A check that does not fit its message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CheckError {
    #[error("checks: message {message} has no signal {signal}")]
    NoSignal {
        /// `checksum` or `counter`.
        field: &'static str,
        message: String,
        signal: String,
    },
    #[error("checks: {message}: checksum {signal} must be one whole byte")]
    ChecksumNotAByte { message: String, signal: String },
}

impl CheckError {
    /// The key of the `[[checks]]` entry the error is about.
    pub fn field(&self) -> &'static str {
        match self {
            CheckError::NoSignal { field, .. } => field,
            CheckError::ChecksumNotAByte { .. } => "checksum",
        }
    }
}

/// Why one frame failed its check. `Copy`, so that rejecting a frame allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum IntegrityFault {
    #[error("payload too short for the checksum")]
    ShortForChecksum,
    #[error("payload too short for the counter")]
    ShortForCounter,
    #[error("checksum 0x{carried:02X}, computed 0x{computed:02X}")]
    Checksum { carried: u8, computed: u8 },
    #[error("alive counter went from {from} to {to}")]
    Counter { from: u64, to: u64 },
}

/// A check, resolved against its message.
#[derive(Debug, Clone)]
pub struct Integrity {
    checksum: Option<(SignalDef, ChecksumAlgorithm, usize)>,
    counter: Option<(SignalDef, u64)>,
    max_step: u64,
    max_bad: u32,
    recover_good: u32,
    last_counter: Option<u64>,
    bad_streak: u32,
    good_streak: u32,
    faulted: bool,
    /// Frames rejected by this check so far.
    pub failures: u64,
}

impl Integrity {
    pub fn new(c: &MessageCheck, m: &MessageDef) -> Result<Self, CheckError> {
        let find = |field: &'static str, name: &str| {
            m.signal_index(name)
                .map(|i| m.signals[i].clone())
                .ok_or_else(|| CheckError::NoSignal {
                    field,
                    message: m.to_string(),
                    signal: name.to_string(),
                })
        };
        let checksum = match &c.checksum {
            Some(name) => {
                let s = find("checksum", name)?;
                // One whole byte: Intel from bit 0 of a byte, Motorola from bit 7 (its MSB).
                let aligned = if s.little_endian { 0 } else { 7 };
                if s.size != 8 || s.start_bit % 8 != aligned {
                    return Err(CheckError::ChecksumNotAByte {
                        message: m.to_string(),
                        signal: name.clone(),
                    });
                }
                let byte = (s.start_bit / 8) as usize;
                Some((s, c.algorithm, byte))
            }
            None => None,
        };
        let counter = match &c.counter {
            Some(name) => {
                let s = find("counter", name)?;
                let modulo = if s.size >= 64 {
                    u64::MAX
                } else {
                    1u64 << s.size
                };
                Some((s, modulo))
            }
            None => None,
        };
        Ok(Integrity {
            checksum,
            counter,
            max_step: c.counter_max_step,
            max_bad: c.max_bad,
            recover_good: c.recover_good,
            last_counter: None,
            bad_streak: 0,
            good_streak: 0,
            faulted: false,
            failures: 0,
        })
    }

    pub fn faulted(&self) -> bool {
        self.faulted
    }

    /// Checks one frame of the message. Ok(true) means use it; Ok(false) means it was good
    /// but the message is still recovering from a fault; Err is the reason it was bad.
    pub fn check(&mut self, id: u32, data: &[u8]) -> Result<bool, IntegrityFault> {
        match self.verdict(id, data) {
            Ok(()) => {
                self.bad_streak = 0;
                self.good_streak = self.good_streak.saturating_add(1);
                if self.faulted && self.good_streak >= self.recover_good {
                    self.faulted = false;
                }
                Ok(!self.faulted)
            }
            Err(why) => {
                self.failures += 1;
                self.good_streak = 0;
                self.bad_streak = self.bad_streak.saturating_add(1);
                if self.bad_streak >= self.max_bad {
                    self.faulted = true;
                }
                Err(why)
            }
        }
    }

    fn verdict(&mut self, id: u32, data: &[u8]) -> Result<(), IntegrityFault> {
        if let Some((s, algorithm, byte)) = &self.checksum {
            let carried = s.raw(data).ok_or(IntegrityFault::ShortForChecksum)? as u8;
            let computed = match algorithm {
                ChecksumAlgorithm::Toyota => {
                    let mut sum = (id & 0xFF) + ((id >> 8) & 0xFF) + data.len() as u32;
                    for (i, b) in data.iter().enumerate() {
                        if i != *byte {
                            sum += u32::from(*b);
                        }
                    }
                    (sum & 0xFF) as u8
                }
                ChecksumAlgorithm::Crc8J1850 => crc8_j1850_parts(&[
                    &(id as u16).to_le_bytes(),
                    &data[..*byte],
                    &data[*byte + 1..],
                ]),
            };
            if carried != computed {
                return Err(IntegrityFault::Checksum { carried, computed });
            }
        }
        if let Some((s, modulo)) = &self.counter {
            let value = s.raw(data).ok_or(IntegrityFault::ShortForCounter)?;
            if let Some(last) = self.last_counter.replace(value) {
                let step = value.wrapping_sub(last) % modulo;
                if step == 0 || step > self.max_step {
                    return Err(IntegrityFault::Counter {
                        from: last,
                        to: value,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::Database;

    const DBC: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\nBO_ 180 SPEED: 8 ECU\n \
        SG_ SPEED : 47|16@0+ (0.01,0) [0|250] \"km/h\" ECU\n \
        SG_ COUNTER : 0|4@1+ (1,0) [0|15] \"\" ECU\n \
        SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] \"\" ECU\n";

    fn integrity(counter: bool) -> Integrity {
        let db = Database::parse(DBC).unwrap();
        let c = MessageCheck {
            message: "SPEED".into(),
            checksum: Some("CHECKSUM".into()),
            algorithm: ChecksumAlgorithm::Toyota,
            counter: counter.then(|| "COUNTER".into()),
            counter_max_step: 1,
            max_bad: 3,
            recover_good: 5,
        };
        Integrity::new(&c, &db.messages()[0]).unwrap()
    }

    /// A frame with Toyota's checksum in byte 7.
    fn frame(counter: u8, corrupt: bool) -> [u8; 8] {
        let mut d = [counter & 0x0F, 0, 0, 0, 0, 0x1D, 0x0B, 0];
        let sum: u32 = 0xB4 + 8 + d[..7].iter().map(|&b| u32::from(b)).sum::<u32>();
        d[7] = (sum & 0xFF) as u8 ^ if corrupt { 0x55 } else { 0 };
        d
    }

    #[test]
    fn real_toyota_speed_frames_pass() {
        // From the comma2k19 RAV4 drive.
        let mut i = integrity(false);
        for hex in ["000000001D0B7A5E", "00000000210B7D65", "00000000250B8A76"] {
            let d: Vec<u8> = (0..8)
                .map(|k| u8::from_str_radix(&hex[2 * k..2 * k + 2], 16).unwrap())
                .collect();
            assert_eq!(i.check(0xB4, &d), Ok(true), "{hex}");
        }
    }

    #[test]
    fn the_counter_must_move_on_and_wraps() {
        let mut i = integrity(true);
        for c in [14u8, 15, 0, 1] {
            assert_eq!(i.check(0xB4, &frame(c, false)), Ok(true), "{c}");
        }
        let repeated = i.check(0xB4, &frame(1, false));
        assert_eq!(
            repeated.unwrap_err().to_string(),
            "alive counter went from 1 to 1"
        );
        assert!(i.check(0xB4, &frame(5, false)).is_err(), "a jump of 4");
    }

    #[test]
    fn three_bad_frames_fault_and_five_good_recover() {
        let mut i = integrity(false);
        assert_eq!(i.check(0xB4, &frame(0, false)), Ok(true));
        for _ in 0..3 {
            assert!(matches!(
                i.check(0xB4, &frame(0, true)),
                Err(IntegrityFault::Checksum { .. })
            ));
        }
        assert!(i.faulted());
        for k in 0..4 {
            assert_eq!(
                i.check(0xB4, &frame(0, false)),
                Ok(false),
                "good frame {k} while recovering"
            );
        }
        assert_eq!(i.check(0xB4, &frame(0, false)), Ok(true));
        assert!(!i.faulted());
        assert_eq!(i.failures, 3);
    }
}
