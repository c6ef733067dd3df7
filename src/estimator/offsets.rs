//! Zero-point offsets of the lateral-acceleration, yaw-rate and steering-angle sensors, learnt
//! while the car drives straight, as an ESC's sensor-offset compensation does.
//!
//! The lateral-velocity kinematics integrate `a_y − ω V_x`, so a constant offset of either
//! sensor becomes a drift of `V_y`. While the car goes straight (small steer, small yaw rate,
//! small lateral acceleration) the true `a_y`, `ω` and steer are zero, so what the sensors read is
//! their offset (or the road's bank, which acts the same way).
//!
//! The start of a turn looks straight for a moment before the thresholds trip, and those
//! samples would pull the offsets towards the turn. So samples are first collected in a
//! pending block and only committed to the mean once the car has stayed straight for
//! `settle` seconds after them; when a turn begins, the pending block is dropped.

/// Thresholds and memory of the learning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetTuning {
    /// Learn only while |steer| (road wheel, rad), |ω − offset| (rad/s) and
    /// |a_y − offset| (m/s²) stay below these.
    pub max_steer: f64,
    pub max_yaw_rate: f64,
    pub max_ay: f64,
    /// How long the car must stay straight after a sample before it counts, s.
    pub settle: f64,
    /// Memory of the mean, s.
    pub memory: f64,
    /// Offsets are clamped to this plausible range (rad/s and m/s²).
    pub max_yaw_offset: f64,
    pub max_ay_offset: f64,
}

impl Default for OffsetTuning {
    fn default() -> Self {
        OffsetTuning {
            max_steer: 0.2_f64.to_radians(),
            max_yaw_rate: 0.01,
            max_ay: 0.25,
            settle: 0.3,
            memory: 120.0,
            max_yaw_offset: 0.03,
            max_ay_offset: 0.5,
        }
    }
}

/// Sums of samples, for a mean.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    weight: f64,
    ay: f64,
    yaw_rate: f64,
    steer: f64,
}

impl Sums {
    fn add(&mut self, other: &Sums) {
        self.weight += other.weight;
        self.ay += other.ay;
        self.yaw_rate += other.yaw_rate;
        self.steer += other.steer;
    }

    fn scale(&mut self, k: f64) {
        self.weight *= k;
        self.ay *= k;
        self.yaw_rate *= k;
        self.steer *= k;
    }
}

#[derive(Debug, Clone, Default)]
pub struct SensorOffsets {
    committed: Sums,
    /// The block of straight samples still filling, summed. Blocks are committed whole, so
    /// their start time is all that needs keeping of their samples' times.
    pending: Sums,
    /// Time of the pending block's first sample.
    pending_start: f64,
    /// The last full block, waiting for a further `settle` of straight driving after it.
    ready: Sums,
    ay: f64,
    yaw_rate: f64,
    steer: f64,
}

impl SensorOffsets {
    /// Learns from one sample at time `time` (s); `dt` is the time since the last one.
    pub fn observe(
        &mut self,
        t: &OffsetTuning,
        time: f64,
        steer: f64,
        yaw_rate: f64,
        ay: f64,
        dt: f64,
    ) {
        self.committed.scale((-dt / t.memory).exp());
        let straight = (steer - self.steer).abs() < t.max_steer
            && (yaw_rate - self.yaw_rate).abs() < t.max_yaw_rate
            && (ay - self.ay).abs() < t.max_ay;
        if !straight {
            self.pending = Sums::default();
            self.ready = Sums::default();
            return;
        }
        // Blocks of `settle` length: when the pending block is full it becomes ready, and a
        // ready block is committed once a further `settle` of straight driving follows it.
        // A turn empties both, so every block lies within one straight run.
        if self.pending.weight == 0.0 {
            self.pending_start = time;
        }
        self.pending.add(&Sums {
            weight: 1.0,
            ay,
            yaw_rate,
            steer,
        });
        if time - self.pending_start >= t.settle {
            if self.ready.weight > 0.0 {
                self.committed.add(&self.ready);
                let w = self.committed.weight;
                self.ay = (self.committed.ay / w).clamp(-t.max_ay_offset, t.max_ay_offset);
                self.yaw_rate =
                    (self.committed.yaw_rate / w).clamp(-t.max_yaw_offset, t.max_yaw_offset);
                self.steer = (self.committed.steer / w).clamp(-t.max_steer, t.max_steer);
            }
            self.ready = self.pending;
            self.pending = Sums::default();
        }
    }

    pub fn ay(&self) -> f64 {
        self.ay
    }

    pub fn yaw_rate(&self) -> f64 {
        self.yaw_rate
    }

    /// Road-wheel angle offset, rad.
    pub fn steer(&self) -> f64 {
        self.steer
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(o: &mut SensorOffsets, from: f64, to: f64, f: impl Fn(f64) -> (f64, f64, f64)) {
        let t = OffsetTuning::default();
        let mut time = from;
        while time < to {
            let (steer, yaw, ay) = f(time);
            o.observe(&t, time, steer, yaw, ay, 0.01);
            time += 0.01;
        }
    }

    #[test]
    fn learns_offsets_when_straight() {
        let mut o = SensorOffsets::default();
        feed(&mut o, 0.0, 3.0, |t| {
            let wobble = if (t * 100.0) as i64 % 2 == 0 {
                0.01
            } else {
                -0.01
            };
            (0.001 + 0.1 * wobble, 0.001 + 0.1 * wobble, 0.05 + wobble)
        });
        assert!((o.steer() - 0.001).abs() < 2e-4);
        assert!((o.ay() - 0.05).abs() < 2e-3, "{}", o.ay());
        assert!((o.yaw_rate() - 0.001).abs() < 2e-4);
    }

    #[test]
    fn the_start_of_a_turn_is_not_learnt() {
        let mut o = SensorOffsets::default();
        // Straight with no offsets, then a ramp into a turn like the `ramp` scenario's: a_y
        // rises by about 2 m/s² per second. The samples before the thresholds trip must not
        // be learnt.
        feed(&mut o, 0.0, 2.0, |_| (0.0, 0.0, 0.0));
        feed(&mut o, 2.0, 4.0, |t| {
            let k = t - 2.0;
            (0.017 * k, 0.12 * k, 2.0 * k)
        });
        assert!(o.ay().abs() < 1e-9, "{}", o.ay());
        assert!(o.yaw_rate().abs() < 1e-9);
    }

    #[test]
    fn a_very_slow_drift_into_a_turn_is_partly_learnt_and_bounded() {
        // The honest limit: a turn that builds up slower than the thresholds can tell apart
        // from straight driving leaks into the offsets, but only by what the thresholds allow.
        let mut o = SensorOffsets::default();
        feed(&mut o, 0.0, 2.0, |_| (0.0, 0.0, 0.0));
        feed(&mut o, 2.0, 6.0, |t| {
            let k = t - 2.0;
            (0.001 * k, 0.008 * k, 0.2 * k)
        });
        assert!(
            o.ay() > 0.0 && o.ay() < OffsetTuning::default().max_ay,
            "{}",
            o.ay()
        );
    }
}
