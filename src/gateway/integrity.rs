//! Alive counters and checksums of input messages, and the fault state they drive.
//!
//! As openpilot's CAN parser does it: each frame of a checked message has its checksum
//! recomputed and its counter compared with the last one. A bad frame is rejected (its values
//! are not used). After `max_bad` bad frames in a row the message is faulted, and the output
//! says "fault" until `recover_good` good frames in a row have come.
//!
//! The algorithms are opendbc's (see [`ChecksumAlgorithm`]). Everything a frame's check needs is
//! resolved once against the message: the checksum's and counter's signals (a value may be split
//! over several signals, most significant first), the byte a byte-wide checksum sits in, and a
//! mask of the bits a sum or bit count leaves out, so checking a frame allocates nothing. The
//! CRC engines are the `crc` crate's.

use crc::{CRC_8_AUTOSAR, CRC_8_SAE_J1850, Crc};

use crate::can::dbc::{MessageDef, SignalDef};
use crate::config::{ChecksumAlgorithm, MessageCheck, SignalParts};

/// CRC-8/AUTOSAR (poly 0x2F, init 0xFF, final XOR 0xFF): VW MQB's, AUTOSAR E2E profile 2's.
const CRC8_AUTOSAR: Crc<u8> = Crc::<u8>::new(&CRC_8_AUTOSAR);
const CRC8_J1850: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);
/// Hyundai/Kia's CRC-8, as opendbc's `hyundaican.py` builds it with crcmod.
const CRC8_HYUNDAI: Crc<u8> = Crc::<u8>::new(&crc::Algorithm {
    width: 8,
    poly: 0x1D,
    init: 0xFD,
    refin: false,
    refout: false,
    xorout: 0xDF,
    check: 0xA1,
    residue: 0x43,
});

/// The data IDs of the MQB chassis messages frictiond may read, per counter value, from
/// opendbc's `volkswagen_mqb_meb_crc_constants`. Other messages need `data_ids` in the config.
const MQB_DATA_IDS: [(u32, &str, [u8; 16]); 9] = [
    (0x086, "LWI_01", [0x86; 16]),
    (0x09F, "LH_EPS_03", [0xF5; 16]),
    (
        0x0FC,
        "ESC_51",
        [
            0x77, 0x5C, 0xA0, 0x89, 0x4B, 0x7C, 0xBB, 0xD6, 0x1F, 0x6C, 0x4F, 0xF6, 0x20, 0x2B,
            0x43, 0xDD,
        ],
    ),
    (
        0x0FD,
        "ESP_21",
        [
            0xB4, 0xEF, 0xF8, 0x49, 0x1E, 0xE5, 0xC2, 0xC0, 0x97, 0x19, 0x3C, 0xC9, 0xF1, 0x98,
            0xD6, 0x61,
        ],
    ),
    (0x101, "ESP_02", [0xAA; 16]),
    (
        0x102,
        "ESC_50",
        [
            0xD7, 0x12, 0x85, 0x7E, 0x0B, 0x34, 0xFA, 0x16, 0x7A, 0x25, 0x2D, 0x8F, 0x04, 0x8E,
            0x5D, 0x35,
        ],
    ),
    (0x106, "ESP_05", [0x07; 16]),
    (0x116, "ESP_10", [0xAC; 16]),
    (
        0x1AB,
        "ESP_33",
        [
            0x13, 0x21, 0x9B, 0x6A, 0x9A, 0x62, 0xD4, 0x65, 0x18, 0xF1, 0xAB, 0x16, 0x32, 0x89,
            0xE7, 0x26,
        ],
    ),
];

/// The built-in MQB data IDs of a CAN ID, if frictiond knows them.
pub fn mqb_data_ids(id: u32) -> Option<&'static [u8; 16]> {
    MQB_DATA_IDS
        .iter()
        .find(|(known, _, _)| *known == id)
        .map(|(_, _, ids)| ids)
}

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
    #[error("checks: {message}: checksum {signal} must be one whole byte for {algorithm}")]
    ChecksumNotAByte {
        message: String,
        signal: String,
        algorithm: &'static str,
    },
    #[error("checks: {message}: checksum {signal} must be 4 bits for {algorithm}, it is {bits}")]
    ChecksumNotANibble {
        message: String,
        signal: String,
        algorithm: &'static str,
        bits: u32,
    },
    #[error("checks: {message}: counter {signal} is {bits} bits; at most 64 in all")]
    CounterTooWide {
        message: String,
        signal: String,
        bits: u32,
    },
    #[error(
        "checks: {message}: volkswagen-mqb needs the 4-bit alive counter, whose value picks \
         the data ID (name it in `counter`)"
    )]
    MqbNeedsCounter { message: String },
    #[error(
        "checks: {message}: no volkswagen-mqb data IDs are built in for this CAN ID; give the \
         16 bytes as data_ids (opendbc's volkswagen_mqb_meb_crc_constants has them)"
    )]
    NoDataIds { message: String },
    #[error("checks: {message}: data_ids must have 16 bytes, one per counter value, got {count}")]
    DataIdCount { message: String, count: usize },
}

impl CheckError {
    /// The key of the `[[checks]]` entry the error is about.
    pub fn field(&self) -> &'static str {
        match self {
            CheckError::NoSignal { field, .. } => field,
            CheckError::ChecksumNotAByte { .. } | CheckError::ChecksumNotANibble { .. } => {
                "checksum"
            }
            CheckError::CounterTooWide { .. } | CheckError::MqbNeedsCounter { .. } => "counter",
            CheckError::NoDataIds { .. } => "algorithm",
            CheckError::DataIdCount { .. } => "data_ids",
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

/// A value carried in one signal or split over several, most significant part first.
#[derive(Debug, Clone)]
struct Field {
    parts: Vec<SignalDef>,
    bits: u32,
}

impl Field {
    fn resolve(
        m: &MessageDef,
        names: &SignalParts,
        field: &'static str,
    ) -> Result<Self, CheckError> {
        let parts = names
            .names()
            .iter()
            .map(|name| {
                m.signal_index(name)
                    .map(|i| m.signals[i].clone())
                    .ok_or_else(|| CheckError::NoSignal {
                        field,
                        message: m.to_string(),
                        signal: name.clone(),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let bits = parts.iter().map(|s| s.size).sum();
        Ok(Field { parts, bits })
    }

    fn value(&self, data: &[u8]) -> Option<u64> {
        self.parts.iter().try_fold(0u64, |v, s| {
            let shifted = if s.size >= 64 { 0 } else { v << s.size };
            Some(shifted | s.raw(data)?)
        })
    }

    /// Sets this field's bits in `mask`.
    fn mark(&self, mask: &mut [u8]) {
        for s in &self.parts {
            let ones = if s.size >= 64 {
                u64::MAX
            } else {
                (1 << s.size) - 1
            };
            // The signal fits the message (the DBC was checked), and `mask` is that long.
            let _ = s.write_raw(ones, mask);
        }
    }
}

/// The longest payload (CAN FD).
const MAX_LEN: usize = 64;

/// A checksum, resolved against its message.
#[derive(Debug, Clone)]
struct Checksum {
    field: Field,
    algorithm: ChecksumAlgorithm,
    /// The byte a byte-wide checksum sits in.
    byte: usize,
    /// The bits the nibble sum and the bit count leave out.
    excluded: [u8; MAX_LEN],
    data_ids: [u8; 16],
}

impl Checksum {
    fn computed(&self, id: u32, data: &[u8], counter: Option<u64>) -> u8 {
        let byte = self.byte;
        let others = || (&data[..byte], &data[byte + 1..]);
        match self.algorithm {
            ChecksumAlgorithm::Toyota => {
                let (before, after) = others();
                // Every byte of the ID, as opendbc's toyota_checksum sums them (a 29-bit ID
                // has four).
                let id_bytes: u32 = id.to_le_bytes().iter().map(|&b| u32::from(b)).sum();
                let sum = id_bytes + data.len() as u32;
                let bytes: u32 = before.iter().chain(after).map(|&b| u32::from(b)).sum();
                ((sum + bytes) & 0xFF) as u8
            }
            ChecksumAlgorithm::Crc8J1850 => {
                let (before, after) = others();
                let mut d = CRC8_J1850.digest();
                d.update(&(id as u16).to_le_bytes());
                d.update(before);
                d.update(after);
                d.finalize()
            }
            ChecksumAlgorithm::VolkswagenMqb => {
                let (before, after) = others();
                let mut d = CRC8_AUTOSAR.digest();
                d.update(before);
                d.update(after);
                // The counter was read before (Integrity::new insists on one).
                d.update(&[self.data_ids[(counter.unwrap_or(0) & 0x0F) as usize]]);
                d.finalize()
            }
            ChecksumAlgorithm::HyundaiCrc8 => {
                let (before, after) = others();
                let mut d = CRC8_HYUNDAI.digest();
                d.update(before);
                d.update(after);
                d.finalize()
            }
            ChecksumAlgorithm::HyundaiNibbleSum => {
                let sum: u32 = self
                    .kept(data)
                    .map(|b| u32::from((b >> 4) + (b & 0x0F)))
                    .sum();
                ((16 - sum % 16) % 16) as u8
            }
            ChecksumAlgorithm::HyundaiBitCount => {
                let ones: u32 = self.kept(data).map(u8::count_ones).sum();
                ((ones ^ 9) & 0x0F) as u8
            }
        }
    }

    /// The payload's bytes without the excluded bits.
    fn kept<'a>(&'a self, data: &'a [u8]) -> impl Iterator<Item = u8> + 'a {
        data.iter().zip(&self.excluded).map(|(b, x)| b & !x)
    }
}

/// A check, resolved against its message.
#[derive(Debug, Clone)]
pub struct Integrity {
    checksum: Option<Checksum>,
    counter: Option<(Field, u64)>,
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
        let counter = match &c.counter {
            Some(names) => {
                let field = Field::resolve(m, names, "counter")?;
                if field.bits > 64 {
                    return Err(CheckError::CounterTooWide {
                        message: m.to_string(),
                        signal: names.to_string(),
                        bits: field.bits,
                    });
                }
                let modulo = if field.bits >= 64 {
                    u64::MAX
                } else {
                    1u64 << field.bits
                };
                Some((field, modulo))
            }
            None => None,
        };
        let checksum = match &c.checksum {
            Some(names) => Some(resolve_checksum(c, m, names, counter.as_ref())?),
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
        let counter = match &self.counter {
            Some((field, _)) => Some(field.value(data).ok_or(IntegrityFault::ShortForCounter)?),
            None => None,
        };
        if let Some(checksum) = &self.checksum {
            if data.len() > MAX_LEN || checksum.byte >= data.len() {
                return Err(IntegrityFault::ShortForChecksum);
            }
            let carried = checksum
                .field
                .value(data)
                .ok_or(IntegrityFault::ShortForChecksum)? as u8;
            let computed = checksum.computed(id, data, counter);
            if carried != computed {
                return Err(IntegrityFault::Checksum { carried, computed });
            }
        }
        if let (Some((_, modulo)), Some(value)) = (&self.counter, counter)
            && let Some(last) = self.last_counter.replace(value)
        {
            // Each frame rejected since the last good one may have carried a step of its own.
            let allowed = self.max_step + u64::from(self.bad_streak);
            let step = value.wrapping_sub(last) % modulo;
            if step == 0 || step > allowed {
                return Err(IntegrityFault::Counter {
                    from: last,
                    to: value,
                });
            }
        }
        Ok(())
    }
}

/// The checksum of a check: its signal(s) checked against what the algorithm needs.
fn resolve_checksum(
    c: &MessageCheck,
    m: &MessageDef,
    names: &SignalParts,
    counter: Option<&(Field, u64)>,
) -> Result<Checksum, CheckError> {
    let algorithm = c.algorithm;
    let field = Field::resolve(m, names, "checksum")?;
    let mut excluded = [0u8; MAX_LEN];
    let len = m.size.min(MAX_LEN);
    field.mark(&mut excluded[..len]);
    let mut byte = 0;
    match algorithm {
        ChecksumAlgorithm::HyundaiNibbleSum | ChecksumAlgorithm::HyundaiBitCount => {
            if field.bits != 4 {
                return Err(CheckError::ChecksumNotANibble {
                    message: m.to_string(),
                    signal: names.to_string(),
                    algorithm: algorithm.name(),
                    bits: field.bits,
                });
            }
            if algorithm == ChecksumAlgorithm::HyundaiBitCount
                && let Some((counter, _)) = counter
            {
                counter.mark(&mut excluded[..len]);
            }
        }
        _ => {
            // One whole byte: Intel from bit 0 of a byte, Motorola from bit 7 (its MSB).
            let s = &field.parts[0];
            let aligned = if s.little_endian { 0 } else { 7 };
            if field.parts.len() != 1 || s.size != 8 || s.start_bit % 8 != aligned {
                return Err(CheckError::ChecksumNotAByte {
                    message: m.to_string(),
                    signal: names.to_string(),
                    algorithm: algorithm.name(),
                });
            }
            byte = (s.start_bit / 8) as usize;
        }
    }
    let mut data_ids = [0u8; 16];
    if algorithm == ChecksumAlgorithm::VolkswagenMqb {
        match counter {
            Some((counter, _)) if counter.bits == 4 => {}
            _ => {
                return Err(CheckError::MqbNeedsCounter {
                    message: m.to_string(),
                });
            }
        }
        let ids =
            match &c.data_ids {
                Some(ids) => ids.as_slice(),
                None => mqb_data_ids(m.id).filter(|_| !m.extended).ok_or_else(|| {
                    CheckError::NoDataIds {
                        message: m.to_string(),
                    }
                })?,
            };
        if ids.len() != 16 {
            return Err(CheckError::DataIdCount {
                message: m.to_string(),
                count: ids.len(),
            });
        }
        data_ids.copy_from_slice(ids);
    }
    Ok(Checksum {
        field,
        algorithm,
        byte,
        excluded,
        data_ids,
    })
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
            checksum: Some(SignalParts::One("CHECKSUM".into())),
            algorithm: ChecksumAlgorithm::Toyota,
            counter: counter.then(|| SignalParts::One("COUNTER".into())),
            data_ids: None,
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
    fn a_toyota_checksum_sums_every_byte_of_a_29_bit_id() {
        // opendbc's toyota_checksum: the length, each byte of the address, each data byte
        // but the checksum's.
        let reference = |address: u32, d: &[u8]| {
            let (mut s, mut a) = (d.len() as u32, address);
            while a != 0 {
                s += a & 0xFF;
                a >>= 8;
            }
            (s + d[..7].iter().map(|&b| u32::from(b)).sum::<u32>()) as u8
        };
        let mut i = integrity(false);
        let mut d = [0, 0, 0, 0, 0, 0x1D, 0x0B, 0];
        d[7] = reference(0x18DA_F110, &d);
        assert_eq!(i.check(0x18DA_F110, &d), Ok(true));
        d[7] = reference(0xB4, &d);
        assert_eq!(i.check(0xB4, &d), Ok(true), "a standard ID as before");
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
    fn the_counter_may_move_on_by_the_frames_rejected_in_between() {
        let mut i = integrity(true);
        assert_eq!(i.check(0xB4, &frame(3, false)), Ok(true));
        assert!(i.check(0xB4, &frame(4, true)).is_err(), "a bad checksum");
        assert_eq!(i.check(0xB4, &frame(5, false)), Ok(true), "5 follows 4");
        assert!(i.check(0xB4, &frame(7, false)).is_err(), "6 is missing");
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

    fn check_of(dbc: &str, toml: &str) -> Integrity {
        check_in(&Database::parse(dbc).unwrap(), toml)
    }

    fn check_in(db: &Database, toml: &str) -> Integrity {
        let c: MessageCheck = toml::from_str(toml).unwrap();
        let (_, m) = db.message_by_name(&c.message).unwrap();
        Integrity::new(&c, m).unwrap()
    }

    fn bytes(hex: &str) -> Vec<u8> {
        (0..hex.len() / 2)
            .map(|k| u8::from_str_radix(&hex[2 * k..2 * k + 2], 16).unwrap())
            .collect()
    }

    const MQB: &str = include_str!("../../dbc/vw_mqb.dbc");

    /// Frames recorded on MQB cars, one per counter value, from opendbc's checksum tests
    /// (`opendbc/can/tests/test_checksums.py`): every data ID of the message is exercised.
    const LWI_01: [&str; 16] = [
        "6b00bd0000000000",
        "ee010a0000000000",
        "d802a90000000000",
        "0303bea212000000",
        "7b04312003000000",
        "8b05e28509000000",
        "6306132100000000",
        "6607050000000000",
        "49080d0000000000",
        "5f097e6001000000",
        "af0a722000000000",
        "590b1b0000000000",
        "a80c060000000000",
        "bc0d722000000000",
        "f90e0f0000000000",
        "600f62c000000000",
    ];
    const ESP_21: [&str; 16] = [
        "66d01f8045050000",
        "87d11f8052050000",
        "cdd21f8050060000",
        "fdd31f8035020000",
        "fad41f8022050000",
        "fdd51f8084040000",
        "2ed61f80f0030000",
        "9fd71f8000000000",
        "1ed81f80b3030000",
        "61d91f806d050000",
        "44da1f8047020000",
        "86db1f803a020000",
        "39dc1f80cb010000",
        "19dd1f8000000000",
        "8cde1f80ba040000",
        "fbdf1f8046000000",
    ];

    #[test]
    fn recorded_mqb_frames_pass_and_any_flipped_bit_fails() {
        let db = Database::parse(MQB).unwrap();
        for (message, id, frames) in [("LWI_01", 0x86, LWI_01), ("ESP_21", 0xFD, ESP_21)] {
            let toml = format!(
                "message = \"{message}\"\nchecksum = \"CHECKSUM\"\nalgorithm = \"volkswagen-mqb\"\n\
                 counter = \"COUNTER\"\ncounter_max_step = 1\nmax_bad = 3\nrecover_good = 5\n"
            );
            let mut i = check_in(&db, &toml);
            for hex in frames {
                assert_eq!(i.check(id, &bytes(hex)), Ok(true), "{message} {hex}");
            }
            // A fresh check (no counter history), so only the CRC can reject.
            for hex in frames {
                let good = bytes(hex);
                for bit in 8..64 {
                    let mut d = good.clone();
                    d[bit / 8] ^= 1 << (bit % 8);
                    let mut fresh = check_in(&db, &toml);
                    assert!(
                        matches!(fresh.check(id, &d), Err(IntegrityFault::Checksum { .. })),
                        "{message} {hex} bit {bit}"
                    );
                }
            }
        }
    }

    #[test]
    fn mqb_needs_a_counter_and_known_or_given_data_ids() {
        let db = Database::parse(MQB).unwrap();
        let (_, m) = db.message_by_name("ESP_05").unwrap();
        let mut c: MessageCheck = toml::from_str(
            "message = \"ESP_05\"\nchecksum = \"CHECKSUM\"\nalgorithm = \"volkswagen-mqb\"\n\
             counter_max_step = 1\nmax_bad = 3\nrecover_good = 5\n",
        )
        .unwrap();
        let e = Integrity::new(&c, m).unwrap_err();
        assert_eq!(e.field(), "counter");
        c.counter = Some(SignalParts::One("COUNTER".into()));
        assert!(
            Integrity::new(&c, m).is_ok(),
            "ESP_05's data IDs are built in"
        );
        // HCA_01 is frictiond's to send, not to read: no data IDs are built in.
        let (_, hca) = db.message_by_name("HCA_01").unwrap();
        c.message = "HCA_01".into();
        let e = Integrity::new(&c, hca).unwrap_err();
        assert!(matches!(e, CheckError::NoDataIds { .. }), "{e}");
        assert_eq!(e.field(), "algorithm");
        c.data_ids = Some(vec![0xDA; 16]);
        let mut i = Integrity::new(&c, hca).unwrap();
        // A recorded HCA_01 frame of opendbc's checksum tests (counter 0).
        assert_eq!(i.check(0x126, &bytes("00300dc005fe0700")), Ok(true));
    }

    /// A message with Hyundai's layouts: WHL_SPD11 (0x386) as in hyundai_can_generated.dbc,
    /// and SCC12's (0x421) checksum nibble in the top of byte 7.
    const HYUNDAI: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ABS\n\n\
        BO_ 902 WHL_SPD11: 8 ABS\n \
        SG_ WHL_SPD_FL : 0|14@1+ (0.03125,0.0) [0.0|511.96875] \"km/h\" ABS\n \
        SG_ WHL_SPD_FR : 16|14@1+ (0.03125,0.0) [0.0|511.96875] \"km/h\" ABS\n \
        SG_ WHL_SPD_RL : 32|14@1+ (0.03125,0.0) [0.0|511.96875] \"km/h\" ABS\n \
        SG_ WHL_SPD_RR : 48|14@1+ (0.03125,0.0) [0.0|511.96875] \"km/h\" ABS\n \
        SG_ WHL_SPD_AliveCounter_LSB : 14|2@1+ (1.0,0.0) [0.0|15.0] \"\" ABS\n \
        SG_ WHL_SPD_AliveCounter_MSB : 30|2@1+ (1.0,0.0) [0.0|15.0] \"\" ABS\n \
        SG_ WHL_SPD_Checksum_LSB : 46|2@1+ (1.0,0.0) [0.0|15.0] \"\" ABS\n \
        SG_ WHL_SPD_Checksum_MSB : 62|2@1+ (1.0,0.0) [0.0|15.0] \"\" ABS\n\n\
        BO_ 1057 SCC12: 8 ABS\n \
        SG_ CR_VSM_Alive : 56|4@1+ (1,0) [0|15] \"\" ABS\n \
        SG_ CR_VSM_ChkSum : 60|4@1+ (1,0) [0|15] \"\" ABS\n \
        SG_ LOW : 0|32@1+ (1,0) [0|0] \"\" ABS\n";

    /// opendbc's safety code (`hyundai_compute_checksum` for 0x386), transcribed as it is
    /// written: its own loop over bytes and bits, its own exclusions.
    fn panda_wheel_speed_checksum(d: &[u8; 8]) -> u8 {
        let mut chksum: u8 = 0;
        for (i, &b) in d.iter().enumerate() {
            for j in 0..8 {
                let excluded = (i == 1 || i == 3 || i == 5 || i == 7) && j >= 6;
                if !excluded {
                    chksum += (b >> j) & 1;
                }
            }
        }
        (chksum ^ 9) & 15
    }

    /// Pseudo-random payloads, reproducible.
    fn payloads(n: usize) -> impl Iterator<Item = [u8; 8]> {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        (0..n).map(move |_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x.to_le_bytes()
        })
    }

    #[test]
    fn hyundai_wheel_speed_checksum_is_opendbcs() {
        let toml = "message = \"WHL_SPD11\"\n\
            checksum = [\"WHL_SPD_Checksum_MSB\", \"WHL_SPD_Checksum_LSB\"]\n\
            algorithm = \"hyundai-bit-count\"\n\
            counter = [\"WHL_SPD_AliveCounter_MSB\", \"WHL_SPD_AliveCounter_LSB\"]\n\
            counter_max_step = 15\nmax_bad = 3\nrecover_good = 5\n";
        for mut d in payloads(500) {
            let c = panda_wheel_speed_checksum(&d);
            // Where opendbc's safety code reads it: byte 7's top bits high, byte 5's low.
            d[7] = (d[7] & 0x3F) | ((c >> 2) << 6);
            d[5] = (d[5] & 0x3F) | ((c & 3) << 6);
            let mut i = check_of(HYUNDAI, toml);
            assert_eq!(i.check(0x386, &d), Ok(true), "{d:02X?}");
            let mut bad = d;
            bad[7] ^= 0x40;
            let mut i = check_of(HYUNDAI, toml);
            assert!(i.check(0x386, &bad).is_err(), "{bad:02X?}");
        }
    }

    #[test]
    fn hyundai_nibble_sum_is_opendbcs() {
        let toml = "message = \"SCC12\"\nchecksum = \"CR_VSM_ChkSum\"\n\
            algorithm = \"hyundai-nibble-sum\"\ncounter_max_step = 1\nmax_bad = 3\nrecover_good = 5\n";
        for mut d in payloads(500) {
            // hyundaican.py: the sum of both nibbles of each byte, the checksum nibble 0.
            d[7] &= 0x0F;
            let sum: u32 = d.iter().map(|&b| u32::from(b / 16 + b % 16)).sum();
            let c = ((0x10 - sum % 0x10) % 0x10) as u8;
            d[7] |= c << 4;
            let mut i = check_of(HYUNDAI, toml);
            assert_eq!(i.check(0x421, &d), Ok(true), "{d:02X?}");
        }
    }

    #[test]
    fn hyundai_crc8_is_crcmods_definition() {
        // crcmod.mkCrcFun(0x11D, initCrc=0xFD, rev=False, xorOut=0xDF), bit by bit.
        fn crcmod(data: &[u8]) -> u8 {
            let mut crc: u8 = 0xFD;
            for &b in data {
                crc ^= b;
                for _ in 0..8 {
                    crc = if crc & 0x80 != 0 {
                        (crc << 1) ^ 0x1D
                    } else {
                        crc << 1
                    };
                }
            }
            crc ^ 0xDF
        }
        assert_eq!(CRC8_HYUNDAI.checksum(b"123456789"), 0xA1);
        for d in payloads(200) {
            assert_eq!(CRC8_HYUNDAI.checksum(&d[..7]), crcmod(&d[..7]));
        }
    }

    #[test]
    fn the_algorithms_insist_on_their_checksum_width() {
        let db = Database::parse(HYUNDAI).unwrap();
        let (_, m) = db.message_by_name("SCC12").unwrap();
        let c: MessageCheck = toml::from_str(
            "message = \"SCC12\"\nchecksum = \"CR_VSM_ChkSum\"\nalgorithm = \"hyundai-crc8\"\n\
             counter_max_step = 1\nmax_bad = 3\nrecover_good = 5\n",
        )
        .unwrap();
        let e = Integrity::new(&c, m).unwrap_err().to_string();
        assert_eq!(
            e,
            "checks: SCC12 (0x421): checksum CR_VSM_ChkSum must be one whole byte for hyundai-crc8"
        );
        let c: MessageCheck = toml::from_str(
            "message = \"SCC12\"\nchecksum = \"LOW\"\nalgorithm = \"hyundai-nibble-sum\"\n\
             counter_max_step = 1\nmax_bad = 3\nrecover_good = 5\n",
        )
        .unwrap();
        let e = Integrity::new(&c, m).unwrap_err().to_string();
        assert!(
            e.contains("must be 4 bits for hyundai-nibble-sum, it is 32"),
            "{e}"
        );
    }
}
