//! Statistics of the head's cycle period as the gateway receives it (the thesis's open item
//! "characterise the dispersion of the period", §5.4, §6).
//!
//! Each head frame brings its cycle counter and what timed it (GPS TIMEPULSE2 or the internal
//! TIMER); its arrival time is the gateway's. The period of a frame is the time since the
//! previous frame divided by the cycles between them; a gap of more than one cycle counts the
//! missing ones and is left out of the period statistics. Kept: count, mean, standard
//! deviation, minimum and maximum, maximum jitter (largest |period − mean|), missed cycles, time-
//! source switches and, at each switch, the step: the switching cycle's period minus the mean
//! of the periods before it.
//!
//! The vehicle sends them once a second as DEBUG_FLOAT_ARRAY `CYCLE` ([`DEBUG_ARRAY_NAME`],
//! layout in [`CycleStats::to_array`]) and logs them at every switch.

use links::frame::TimeSource;

/// DEBUG_FLOAT_ARRAY name of the statistics.
pub const DEBUG_ARRAY_NAME: &str = "CYCLE";
/// DEBUG_FLOAT_ARRAY array_id of the statistics.
pub const DEBUG_ARRAY_ID: u16 = 50;
/// Entries of [`CycleStats::to_array`].
pub const ARRAY_LEN: usize = 14;

/// Running statistics of one series (Welford).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Running {
    n: u64,
    mean: f64,
    m2: f64,
    min: f64,
    max: f64,
}

impl Running {
    fn push(&mut self, x: f64) {
        self.n += 1;
        if self.n == 1 {
            self.min = x;
            self.max = x;
        } else {
            self.min = self.min.min(x);
            self.max = self.max.max(x);
        }
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    fn std(&self) -> f64 {
        if self.n > 1 {
            (self.m2 / (self.n - 1) as f64).sqrt()
        } else {
            0.0
        }
    }
}

/// One time-source switch as received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    /// The source from this cycle on.
    pub source: TimeSource,
    /// The head's cycle counter at the switch.
    pub cycle: u32,
    /// The switching cycle's period minus the mean period before it, µs (`None` if the
    /// switching frame followed a gap).
    pub step_us: Option<f64>,
}

/// The cycle-period statistics.
#[derive(Debug, Clone, Default)]
pub struct CycleStats {
    last: Option<(u64, u32)>,
    all: Running,
    by_source: [Running; 2],
    /// Recent periods (exponential mean over ≈ 25 cycles) for the switch step.
    recent_mean_us: Option<f64>,
    max_jitter_us: f64,
    missed: u64,
    switches: u64,
    source: TimeSource,
    last_switch: Option<Switch>,
    last_period_us: Option<f64>,
}

fn source_index(s: TimeSource) -> usize {
    match s {
        TimeSource::TimePulse => 0,
        TimeSource::Timer => 1,
    }
}

impl CycleStats {
    /// No frames yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A frame arrived at `t_us` (gateway clock) with the head's `cycle` counter, timed by
    /// `source`; `switched` is the frame's own "source switched at this cycle" flag. Returns
    /// the switch when this frame is one.
    pub fn on_frame(
        &mut self,
        t_us: u64,
        cycle: u32,
        source: TimeSource,
        switched: bool,
    ) -> Option<Switch> {
        let mut period = None;
        if let Some((t0, c0)) = self.last {
            let dc = cycle.wrapping_sub(c0);
            if dc == 0 || dc > 1_000_000 || t_us < t0 {
                // A repeated or restarted counter: start afresh from here.
            } else {
                if dc > 1 {
                    self.missed += u64::from(dc - 1);
                } else {
                    period = Some((t_us - t0) as f64);
                }
            }
        }
        self.last = Some((t_us, cycle));
        let changed = self.all.n > 0 && source != self.source;
        let is_switch = switched || changed;
        let mut event = None;
        if is_switch && (self.all.n > 0 || switched) {
            self.switches += 1;
            let step_us = match (period, self.recent_mean_us) {
                (Some(p), Some(m)) => Some(p - m),
                _ => None,
            };
            let s = Switch {
                source,
                cycle,
                step_us,
            };
            self.last_switch = Some(s);
            event = Some(s);
        }
        self.source = source;
        if let Some(p) = period {
            self.all.push(p);
            if !is_switch {
                self.by_source[source_index(source)].push(p);
            }
            self.max_jitter_us = self.max_jitter_us.max((p - self.all.mean).abs());
            self.recent_mean_us = Some(match self.recent_mean_us {
                Some(m) if !is_switch => m + (p - m) / 25.0,
                Some(m) => m,
                None => p,
            });
            self.last_period_us = Some(p);
        }
        event
    }

    /// Periods counted.
    pub fn count(&self) -> u64 {
        self.all.n
    }

    /// Mean period, µs.
    pub fn mean_us(&self) -> f64 {
        self.all.mean
    }

    /// Standard deviation of the period, µs.
    pub fn std_us(&self) -> f64 {
        self.all.std()
    }

    /// Largest |period − mean| seen, µs.
    pub fn max_jitter_us(&self) -> f64 {
        self.max_jitter_us
    }

    /// Cycles missing from the counter sequence.
    pub fn missed_cycles(&self) -> u64 {
        self.missed
    }

    /// Time-source switches seen.
    pub fn switches(&self) -> u64 {
        self.switches
    }

    /// The latest switch.
    pub fn last_switch(&self) -> Option<Switch> {
        self.last_switch
    }

    /// The current time source.
    pub fn source(&self) -> TimeSource {
        self.source
    }

    /// Mean period of the cycles timed by `source`, µs (`None` before any).
    pub fn mean_by_source_us(&self, source: TimeSource) -> Option<f64> {
        let r = &self.by_source[source_index(source)];
        (r.n > 0).then_some(r.mean)
    }

    /// The statistics as DEBUG_FLOAT_ARRAY data:
    /// `[0]` periods counted, `[1]` mean µs, `[2]` std dev µs, `[3]` max jitter µs, `[4]`
    /// missed cycles, `[5]` time source (0 TIMEPULSE2, 1 TIMER), `[6]` switches, `[7]` last
    /// switch's step µs, `[8]` last switch's new source (0/1), `[9]` min period µs, `[10]` max
    /// period µs, `[11]` mean period of the steady TIMEPULSE2 cycles µs, `[12]` mean period of
    /// the steady TIMER cycles µs, `[13]` last period µs. Values not known yet are −1 (a
    /// step may be negative too: read it only when `[6]` > 0). The switching cycles themselves
    /// count in `[1]`–`[3]` but not in `[11]`–`[12]`.
    pub fn to_array(&self) -> [f32; ARRAY_LEN] {
        // -1 for "none" rather than NaN, so that equal statistics compare equal.
        let opt = |x: Option<f64>| x.map_or(-1.0, |v| v as f32);
        [
            self.all.n as f32,
            self.all.mean as f32,
            self.all.std() as f32,
            self.max_jitter_us as f32,
            self.missed as f32,
            source_index(self.source) as f32,
            self.switches as f32,
            opt(self.last_switch.and_then(|s| s.step_us)),
            opt(self.last_switch.map(|s| source_index(s.source) as f64)),
            self.all.min as f32,
            self.all.max as f32,
            opt(self.mean_by_source_us(TimeSource::TimePulse)),
            opt(self.mean_by_source_us(TimeSource::Timer)),
            opt(self.last_period_us),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_pulse_then_timer_and_back() {
        let mut s = CycleStats::new();
        let mut t = 0u64;
        let mut cycle = 0u32;
        let mut frame = |s: &mut CycleStats, dt: u64, src, sw| {
            t += dt;
            cycle += 1;
            s.on_frame(t, cycle, src, sw)
        };
        assert!(frame(&mut s, 0, TimeSource::TimePulse, false).is_none());
        for _ in 0..100 {
            assert!(frame(&mut s, 20_000, TimeSource::TimePulse, false).is_none());
        }
        assert_eq!(s.mean_us(), 20_000.0);
        assert_eq!(s.std_us(), 0.0);
        // Pulse lost: the TIMEOUT cycle is 20.1 ms, then the TIMER's 20.0 ms.
        let sw = frame(&mut s, 20_100, TimeSource::Timer, true).unwrap();
        assert_eq!(sw.source, TimeSource::Timer);
        assert!((sw.step_us.unwrap() - 100.0).abs() < 1e-6);
        for _ in 0..50 {
            assert!(frame(&mut s, 20_000, TimeSource::Timer, false).is_none());
        }
        // Pulse back: its edge comes 19.9 ms after the last TIMER cycle.
        let sw = frame(&mut s, 19_900, TimeSource::TimePulse, true).unwrap();
        assert_eq!(sw.source, TimeSource::TimePulse);
        assert!((sw.step_us.unwrap() + 100.0).abs() < 1e-6);
        assert_eq!(s.switches(), 2);
        assert!((s.max_jitter_us() - 100.0).abs() < 1.0);
        assert!(s.std_us() > 0.0);
        assert_eq!(s.missed_cycles(), 0);
        assert_eq!(
            s.mean_by_source_us(TimeSource::Timer).map(f64::round),
            Some(20_000.0)
        );
        let a = s.to_array();
        assert_eq!(a[6], 2.0);
        assert_eq!(a[8], 0.0);
        assert!((a[7] + 100.0).abs() < 0.01);
    }

    #[test]
    fn gaps_count_missed_cycles_and_no_period() {
        let mut s = CycleStats::new();
        s.on_frame(0, 10, TimeSource::TimePulse, false);
        s.on_frame(20_000, 11, TimeSource::TimePulse, false);
        s.on_frame(100_000, 15, TimeSource::TimePulse, false);
        assert_eq!(s.missed_cycles(), 3);
        assert_eq!(s.count(), 1);
        // Wrapping counter.
        s.on_frame(120_000, u32::MAX, TimeSource::TimePulse, false);
        s.on_frame(140_000, 0, TimeSource::TimePulse, false);
        assert_eq!(s.count(), 2);
        // Time going backwards, repeated counter: ignored, never a panic.
        s.on_frame(10, 1, TimeSource::TimePulse, false);
        s.on_frame(10, 1, TimeSource::TimePulse, false);
        assert_eq!(s.count(), 2);
        assert_eq!(s.to_array()[7], -1.0);
    }
}
