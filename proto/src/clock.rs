//! The one clock, handed down. Pure cores never read a clock: a service shell
//! reads its own (or a virtual fleet advances one) and passes the moment in.
//!
//! A moment has two faces: a monotonic instant for the core's timers (retries,
//! deadlines, periods; it never steps back) and the fleet's wall-clock seconds
//! for the stamps in messages (`t_s`, `received_s`: seconds since the UNIX
//! epoch, which people and other services read). A shell's [`Clock`] keeps the
//! two together: wall seconds advance with the monotonic clock from one
//! reading of the system clock, so a stepped system clock cannot age every
//! pose or freeze a controller.

use std::time::{Duration, Instant};

/// A moment as a shell gives it to a pure core.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Now {
    /// For timers.
    pub mono: Instant,
    /// For stamps: seconds since the UNIX epoch on the fleet's clock.
    pub wall_s: f64,
}

impl Now {
    /// The same clock `d` later.
    pub fn after(self, d: Duration) -> Now {
        Now {
            mono: self.mono + d,
            wall_s: self.wall_s + d.as_secs_f64(),
        }
    }

    /// Seconds from `earlier` to this moment (0 if it is not earlier).
    pub fn since_s(self, earlier: Now) -> f64 {
        self.mono
            .saturating_duration_since(earlier.mono)
            .as_secs_f64()
    }
}

/// Where a shell's moments come from: the machine's clocks, or a virtual one.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    mono0: Instant,
    wall0_s: f64,
    /// Some: virtual, at this offset from the start, moved only by
    /// [`Clock::advance_to`].
    virtual_at: Option<Duration>,
}

impl Clock {
    /// The machine's clocks: wall seconds read once, then advanced with the
    /// monotonic clock.
    pub fn system() -> Clock {
        Clock {
            mono0: Instant::now(),
            wall0_s: crate::now_s(),
            virtual_at: None,
        }
    }

    /// A virtual clock that starts at `wall0_s` and moves only when told.
    /// Its monotonic instants are an arbitrary base plus the virtual time:
    /// only their differences mean anything, and those are exact.
    pub fn starting_at(wall0_s: f64) -> Clock {
        Clock {
            mono0: Instant::now(),
            wall0_s,
            virtual_at: Some(Duration::ZERO),
        }
    }

    pub fn is_virtual(&self) -> bool {
        self.virtual_at.is_some()
    }

    /// Time since the clock started.
    pub fn elapsed(&self) -> Duration {
        self.virtual_at.unwrap_or_else(|| self.mono0.elapsed())
    }

    pub fn now(&self) -> Now {
        let e = self.elapsed();
        Now {
            mono: self.mono0 + e,
            wall_s: self.wall0_s + e.as_secs_f64(),
        }
    }

    /// The moment `elapsed` after the start.
    pub fn at(&self, elapsed: Duration) -> Now {
        Now {
            mono: self.mono0 + elapsed,
            wall_s: self.wall0_s + elapsed.as_secs_f64(),
        }
    }

    /// Move a virtual clock on to `elapsed` after its start (never back). A
    /// system clock ignores it.
    pub fn advance_to(&mut self, elapsed: Duration) {
        if let Some(t) = &mut self.virtual_at {
            *t = (*t).max(elapsed);
        }
    }

    /// How long after the start a monotonic instant of this clock is.
    pub fn offset_of(&self, mono: Instant) -> Duration {
        mono.saturating_duration_since(self.mono0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_virtual_clock_moves_only_when_told_and_never_back() {
        let mut c = Clock::starting_at(1000.0);
        let a = c.now();
        assert_eq!(c.now(), a);
        c.advance_to(Duration::from_millis(1500));
        let b = c.now();
        assert_eq!(b.wall_s, 1001.5);
        assert_eq!(b.since_s(a), 1.5);
        c.advance_to(Duration::from_millis(10));
        assert_eq!(c.now(), b, "a virtual clock does not step back");
        assert_eq!(a.after(Duration::from_millis(1500)), b);
    }
}
