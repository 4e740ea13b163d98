//! Per-stage time budgets: stage timings through the hal clock, overrun flags and counters.
//!
//! Policy `Report` (the default) only flags and counts overruns, so the poses never depend on timing and
//! runs are bit-identical. Policy `Degrade` also makes the tracker skip optional work on the following
//! steps (see `pipeline`); its output then depends on the clock and is no longer deterministic.

use posestreamer_hal::Clock;

/// The stages of a step, in pipeline order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The observation RPF scores against: edge map and distance transform (of the event frame, or
    /// of an RGB frame when the window is sparse).
    Events,
    /// M3D: event accumulation, features, LK, clustering, triangulation.
    M3d,
    /// AMQ: pivot rotation from the pose history.
    Amq,
    /// RPF: hypotheses, rendering, scoring, refinement (and initialisation when it runs).
    Rpf,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Self; 4] = [Self::Events, Self::M3d, Self::Amq, Self::Rpf];

    /// Index into per-stage arrays.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name, as in the profile's `[budget]` keys.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Events => "events",
            Self::M3d => "m3d",
            Self::Amq => "amq",
            Self::Rpf => "rpf",
        }
    }
}

/// Number of stages.
pub const STAGE_COUNT: usize = Stage::ALL.len();

/// What the tracker does when a stage runs past its budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OverrunPolicy {
    /// Flag and count only; output independent of timing (deterministic).
    #[default]
    Report,
    /// Also skip optional work (RPF refinement, then RPF) on the next step; output depends on the clock.
    Degrade,
}

/// Time budgets per stage and per step, µs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budgets {
    /// Budget of each stage, indexed by [`Stage::index`], µs.
    pub stage_us: [u32; STAGE_COUNT],
    /// Budget of a whole step, µs.
    pub step_us: u32,
    /// Overrun policy.
    pub policy: OverrunPolicy,
}

/// The default budgets: the design of 1000 steps/s on one core at 346 × 260 (1000 µs a step),
/// split by stage — observation 150, M3D 450, AMQ 20, RPF 350 µs (970 µs; the rest is slack for the
/// step's own bookkeeping).
pub const DESIGN_BUDGETS_US: ([u32; STAGE_COUNT], u32) = ([150, 450, 20, 350], 1000);

impl Default for Budgets {
    fn default() -> Self {
        Self {
            stage_us: DESIGN_BUDGETS_US.0,
            step_us: DESIGN_BUDGETS_US.1,
            policy: OverrunPolicy::Report,
        }
    }
}

/// The measured durations of one step, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepTiming {
    /// Duration of each stage (0 when skipped), µs.
    pub stage_us: [u32; STAGE_COUNT],
    /// Duration of the whole step, µs.
    pub step_us: u32,
    /// Bit `i` set when stage `i` overran; bit [`STAGE_COUNT`] when the step overran.
    pub overrun_mask: u8,
}

impl StepTiming {
    /// True when any stage or the step ran past its budget.
    pub const fn overran(&self) -> bool {
        self.overrun_mask != 0
    }
}

/// Running counts of overruns since construction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OverrunCounters {
    /// Overruns per stage.
    pub stage: [u64; STAGE_COUNT],
    /// Steps whose total ran past the step budget.
    pub step: u64,
    /// Steps with any overrun.
    pub any: u64,
}

/// Measures the stages of one step against the budgets.
#[derive(Debug)]
pub struct StepClock<'c, C: Clock> {
    clock: &'c mut C,
    budgets: Budgets,
    step_start_us: u64,
    stage_start_us: u64,
    timing: StepTiming,
}

impl<'c, C: Clock> StepClock<'c, C> {
    /// Starts timing a step now.
    pub fn start(clock: &'c mut C, budgets: Budgets) -> Self {
        let now = clock.now_us();
        Self {
            clock,
            budgets,
            step_start_us: now,
            stage_start_us: now,
            timing: StepTiming::default(),
        }
    }

    /// Marks the start of a stage.
    pub fn begin(&mut self) {
        self.stage_start_us = self.clock.now_us();
    }

    /// Marks the end of `stage`, started by the last [`StepClock::begin`]; returns true on an overrun.
    pub fn end(&mut self, stage: Stage) -> bool {
        let dt = self.clock.now_us().saturating_sub(self.stage_start_us);
        let dt = u32::try_from(dt).unwrap_or(u32::MAX);
        let i = stage.index();
        self.timing.stage_us[i] = self.timing.stage_us[i].saturating_add(dt);
        let over = self.timing.stage_us[i] > self.budgets.stage_us[i];
        if over {
            self.timing.overrun_mask |= 1 << i;
        }
        over
    }

    /// Time spent in the step so far, µs.
    pub fn elapsed_us(&mut self) -> u64 {
        self.clock.now_us().saturating_sub(self.step_start_us)
    }

    /// Ends the step, adds its overruns to `counters` and returns the timing.
    pub fn finish(mut self, counters: &mut OverrunCounters) -> StepTiming {
        let total = self.elapsed_us();
        self.timing.step_us = u32::try_from(total).unwrap_or(u32::MAX);
        if self.timing.step_us > self.budgets.step_us {
            self.timing.overrun_mask |= 1 << STAGE_COUNT;
            counters.step += 1;
        }
        for (i, c) in counters.stage.iter_mut().enumerate() {
            if self.timing.overrun_mask & (1 << i) != 0 {
                *c += 1;
            }
        }
        if self.timing.overran() {
            counters.any += 1;
        }
        self.timing
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use posestreamer_hal::ManualClock;

    #[test]
    fn stages_are_timed_and_overruns_counted() {
        // Every read advances the fake clock by 30 µs.
        let mut clock = ManualClock::new(0, 30);
        let budgets = Budgets {
            stage_us: [100, 10, 100, 100],
            step_us: 1000,
            ..Budgets::default()
        };
        let mut counters = OverrunCounters::default();
        let mut sc = StepClock::start(&mut clock, budgets);
        sc.begin();
        assert!(!sc.end(Stage::Events));
        sc.begin();
        assert!(sc.end(Stage::M3d), "30 µs > 10 µs budget");
        let t = sc.finish(&mut counters);
        assert_eq!(t.stage_us, [30, 30, 0, 0]);
        assert_eq!(t.step_us, 150);
        assert_eq!(t.overrun_mask, 0b0010);
        assert_eq!(
            counters,
            OverrunCounters {
                stage: [0, 1, 0, 0],
                step: 0,
                any: 1
            }
        );
    }

    #[test]
    fn step_budget_overrun_sets_its_own_bit() {
        let mut clock = ManualClock::new(0, 600);
        let mut counters = OverrunCounters::default();
        let budgets = Budgets {
            stage_us: [u32::MAX; 4],
            step_us: 1000,
            ..Budgets::default()
        };
        let mut sc = StepClock::start(&mut clock, budgets);
        sc.begin();
        sc.end(Stage::Rpf);
        let t = sc.finish(&mut counters);
        assert_eq!(t.overrun_mask, 1 << STAGE_COUNT);
        assert_eq!(counters.step, 1);
    }
}
