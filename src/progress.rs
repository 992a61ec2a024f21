//! Progress reporting and cancellation for long operations.
//!
//! A stage counts its work units on a [`Tracker`]; the tracker forwards a throttled, monotone
//! (non-decreasing) fraction in [0, 1] to the caller's [`Progress`] sink (serialized by a mutex,
//! the last one exactly 1.0 on success) and turns a cancel request into [`Error::Cancelled`] at
//! the stage's next checkpoint. The sink is called when the fraction has grown by 1 % since the
//! last call, or when [`INTERVAL`] has passed since the last call (or the start) at a
//! checkpoint, so a long operation reports, and can be cancelled, at least every 50 ms of work
//! whatever its size (issue 20: at 2^32 Metro samples the first call used to come after 77 s).

use std::ops::ControlFlow;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};

/// Receives progress; return `ControlFlow::Break(())` to cancel.
pub trait Progress: Sync {
    fn report(&self, fraction: f32) -> ControlFlow<()>;
}

impl<F: Fn(f32) -> ControlFlow<()> + Sync> Progress for F {
    fn report(&self, fraction: f32) -> ControlFlow<()> {
        self(fraction)
    }
}

pub struct Tracker<'a> {
    sink: Option<&'a dyn Progress>,
    total: u64,
    done: AtomicU64,
    cancelled: AtomicBool,
    /// Last fraction passed to the sink and when; the lock also serializes the calls.
    last: Mutex<(f32, Instant)>,
}

const STEP: f32 = 0.01;

/// Longest time between two calls of the sink while work is being counted.
pub const INTERVAL: Duration = Duration::from_millis(50);

impl<'a> Tracker<'a> {
    pub fn new(sink: Option<&'a dyn Progress>, total: u64) -> Tracker<'a> {
        Tracker {
            sink,
            total: total.max(1),
            done: AtomicU64::new(0),
            cancelled: AtomicBool::new(false),
            last: Mutex::new((0.0, Instant::now())),
        }
    }

    /// Records `units` of finished work; Err(Cancelled) once the sink has asked to stop.
    pub fn advance(&self, units: u64) -> Result<()> {
        let done = self.done.fetch_add(units, Ordering::Relaxed) + units;
        if let Some(sink) = self.sink {
            // Never report 1.0 before `finish`: the last call on success is the only 1.0.
            let fraction = (done as f64 / self.total as f64).min(0.999) as f32;
            // Never wait for the lock: a callback may itself run a parallel lm_* call that
            // needs this pool's workers, and a worker blocked here would deadlock it. If
            // another thread is reporting, this update is simply skipped (throttled anyway).
            let mut last = match self.last.try_lock() {
                Ok(guard) => guard,
                Err(std::sync::TryLockError::Poisoned(e)) => e.into_inner(),
                Err(std::sync::TryLockError::WouldBlock) => return self.check(),
            };
            let due = fraction >= last.0 + STEP || (fraction >= last.0 && last.1.elapsed() >= INTERVAL);
            if due && !self.cancelled.load(Ordering::Relaxed) {
                *last = (fraction, Instant::now());
                if sink.report(fraction).is_break() {
                    self.cancelled.store(true, Ordering::Relaxed);
                }
            }
        }
        self.check()
    }

    /// Err(Cancelled) if the sink asked to stop.
    pub fn check(&self) -> Result<()> {
        if self.cancelled.load(Ordering::Relaxed) { Err(Error::Cancelled) } else { Ok(()) }
    }

    /// Reports 1.0 (the operation succeeded). A cancel requested at this last call still cancels.
    pub fn finish(&self) -> Result<()> {
        self.check()?;
        if let Some(sink) = self.sink {
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            *last = (1.0, Instant::now());
            if sink.report(1.0).is_break() {
                self.cancelled.store(true, Ordering::Relaxed);
            }
        }
        self.check()
    }
}

/// A nested stage's progress, counted as `units` of its parent tracker's work; a cancel on the
/// parent cancels the stage.
pub struct Phase<'t, 'a> {
    tracker: &'t Tracker<'a>,
    units: u64,
    done: AtomicU64,
}

impl<'a> Tracker<'a> {
    pub fn phase(&self, units: u64) -> Phase<'_, 'a> {
        Phase { tracker: self, units, done: AtomicU64::new(0) }
    }
}

impl Progress for Phase<'_, '_> {
    fn report(&self, fraction: f32) -> ControlFlow<()> {
        let target = (fraction.clamp(0.0, 1.0) as f64 * self.units as f64) as u64;
        let before = self.done.fetch_max(target, Ordering::Relaxed);
        let r = if target > before { self.tracker.advance(target - before) } else { self.tracker.check() };
        if r.is_err() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractions_are_monotone_throttled_and_end_at_one() {
        let seen = Mutex::new(Vec::new());
        let sink = |f: f32| {
            seen.lock().unwrap().push(f);
            ControlFlow::Continue(())
        };
        let start = Instant::now();
        let t = Tracker::new(Some(&sink), 100_000);
        for _ in 0..100_000 {
            t.advance(1).unwrap();
        }
        t.finish().unwrap();
        let seen = seen.into_inner().unwrap();
        // 1 % steps, plus at most one call per INTERVAL of the loop's time.
        assert!(
            seen.len() <= 101 + (start.elapsed().as_millis() / INTERVAL.as_millis()) as usize,
            "{} calls",
            seen.len()
        );
        assert!(seen.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(*seen.last().unwrap(), 1.0);
        assert_eq!(seen.iter().filter(|&&f| f == 1.0).count(), 1);
    }

    #[test]
    fn break_cancels_at_the_next_checkpoint() {
        let sink = |f: f32| {
            if f > 0.5 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        };
        let t = Tracker::new(Some(&sink), 100);
        let mut stopped_at = None;
        for i in 0..100 {
            if t.advance(1).is_err() {
                stopped_at = Some(i);
                break;
            }
        }
        assert_eq!(stopped_at, Some(50));
        assert_eq!(t.finish(), Err(Error::Cancelled));
    }

    #[test]
    fn a_phase_counts_into_its_parent_and_carries_its_cancel() {
        let seen = Mutex::new(Vec::new());
        let sink = |f: f32| {
            seen.lock().unwrap().push(f);
            if f > 0.7 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        };
        let parent = Tracker::new(Some(&sink), 200);
        parent.advance(100).unwrap();
        let phase = parent.phase(100);
        let inner = Tracker::new(Some(&phase), 10);
        let mut stopped = None;
        for i in 0..10 {
            if inner.advance(1).is_err() {
                stopped = Some(i);
                break;
            }
        }
        // 100 + 10 per inner step: the parent passes 0.7 at the 5th step and cancels both.
        assert_eq!(stopped, Some(4));
        assert_eq!(parent.check(), Err(Error::Cancelled));
        assert!(seen.lock().unwrap().windows(2).all(|w| w[0] <= w[1]));
    }

    /// Issue 20 defect 2: the first call came only after 1 % of the work.
    #[test]
    fn slow_work_reports_every_interval_before_one_percent() {
        let seen = Mutex::new(Vec::new());
        let sink = |f: f32| {
            seen.lock().unwrap().push((f, Instant::now()));
            ControlFlow::Continue(())
        };
        // 10^9 units at 1 per ms would take 11 days to reach 1 %.
        let t = Tracker::new(Some(&sink), 1_000_000_000);
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(400) {
            std::thread::sleep(Duration::from_millis(1));
            t.advance(1).unwrap();
        }
        let seen = seen.into_inner().unwrap();
        assert!(seen.len() >= 4, "{} calls in 400 ms", seen.len());
        let mut before = start;
        for &(f, at) in &seen {
            assert!(at - before < Duration::from_millis(100), "a gap of {:?}", at - before);
            assert!(f < 0.01);
            before = at;
        }
    }

    /// Issue 20 defect 2: a cancel requested by the first call lands at the next checkpoint.
    #[test]
    fn slow_work_cancels_within_200_ms() {
        let sink = |_: f32| ControlFlow::Break(());
        let t = Tracker::new(Some(&sink), u64::MAX / 2);
        let start = Instant::now();
        let r = loop {
            std::thread::sleep(Duration::from_millis(1));
            if let Err(e) = t.advance(1) {
                break e;
            }
            assert!(start.elapsed() < Duration::from_secs(5), "never cancelled");
        };
        assert_eq!(r, Error::Cancelled);
        assert!(start.elapsed() < Duration::from_millis(200), "{:?}", start.elapsed());
    }
}
