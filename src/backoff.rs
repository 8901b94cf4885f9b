//! The one retry wait of every shell: doubling from a first wait to a ceiling, reset by a
//! success. The broker connections, the collector's archive, the outbox's deliveries and the
//! input task's restarts all use it, so "how long until it tries again" has one answer.

use std::time::Duration;

/// A wait that doubles per failure from `first` up to `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    first: Duration,
    max: Duration,
    current: Duration,
}

impl Backoff {
    /// Starts at `first`; a `max` below `first` is raised to it.
    pub fn new(first: Duration, max: Duration) -> Backoff {
        Backoff {
            first,
            max: max.max(first),
            current: first,
        }
    }

    /// The wait to use now; the next one is twice as long (at most `max`).
    pub fn next_wait(&mut self) -> Duration {
        let now = self.current;
        self.current = (self.current * 2).min(self.max);
        now
    }

    /// The wait [`Backoff::next_wait`] would return, without advancing.
    pub fn peek(&self) -> Duration {
        self.current
    }

    /// After a success: the next failure waits `first` again.
    pub fn reset(&mut self) {
        self.current = self.first;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_ceiling_and_resets() {
        let ms = Duration::from_millis;
        let mut b = Backoff::new(ms(100), ms(500));
        let waits: Vec<_> = (0..5).map(|_| b.next_wait()).collect();
        assert_eq!(waits, [ms(100), ms(200), ms(400), ms(500), ms(500)]);
        b.reset();
        assert_eq!(b.peek(), ms(100));
        assert_eq!(Backoff::new(ms(100), ms(1)).next_wait(), ms(100));
    }
}
