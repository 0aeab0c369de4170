//! Who may talk to a server with a token: the token's check, the pace of guesses from one
//! address, and the connections still waiting to say hello.

use std::collections::{HashMap, VecDeque};
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::Notify;
use tokio::time::Instant;

/// The shortest token accepted: shorter ones can be guessed.
pub const MIN_TOKEN_LEN: usize = 16;

/// A token too short to be secret, of this many bytes.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("a token must be at least {MIN_TOKEN_LEN} bytes (got {0}); make one with `head -c 18 /dev/urandom | base64`")]
pub struct ShortToken(pub usize);

/// Refuses a token too short to be secret.
pub fn check_token(token: &str) -> Result<(), ShortToken> {
    match token.len() {
        n if n < MIN_TOKEN_LEN => Err(ShortToken(n)),
        _ => Ok(()),
    }
}

/// Compares tokens in time independent of where they differ.
pub fn token_matches(expected: &str, given: &str) -> bool {
    let (a, b) = (expected.as_bytes(), given.as_bytes());
    let mut diff = a.len() ^ b.len();
    for i in 0..a.len().max(b.len()) {
        diff |= (a.get(i).copied().unwrap_or(0) ^ b.get(i).copied().unwrap_or(0)) as usize;
    }
    diff == 0
}

/// Most addresses remembered for their wrong guesses; past it, expired ones are forgotten,
/// and a new one is not remembered (its guesses are still slowed one by one).
const MAX_ADDRESSES: usize = 10_000;

/// Spaces the token checks of an address that has guessed wrong: one check per `interval`,
/// however many connections it opens, where each connection alone could check one every
/// `interval` and many in parallel would check many.
#[derive(Debug)]
pub struct Throttle {
    interval: Duration,
    /// When each address that guessed wrong may have its next token checked.
    next: Mutex<HashMap<IpAddr, Instant>>,
}

impl Throttle {
    /// One check per `interval` for an address after a wrong guess.
    pub fn new(interval: Duration) -> Self {
        Self {
            interval,
            next: Mutex::default(),
        }
    }

    /// Checks a token from `ip` with `matches`, once it is `ip`'s turn: at once if it has
    /// not guessed wrong lately, else in the next free slot. `Err` with the wait, and no
    /// check, when that slot would come after `deadline`.
    pub async fn check(&self, ip: IpAddr, deadline: Instant, matches: impl FnOnce() -> bool) -> Result<bool, Duration> {
        let at = {
            let mut next = self.next.lock().unwrap_or_else(|p| p.into_inner());
            let now = Instant::now();
            match next.get_mut(&ip) {
                Some(slot) if *slot > now => {
                    if *slot > deadline {
                        return Err(*slot - now);
                    }
                    let at = *slot;
                    *slot += self.interval;
                    at
                }
                _ => {
                    // Checked and recorded under the lock: of a burst of guesses from a new
                    // address, only the first is checked before its failure is known.
                    let good = matches();
                    if !good {
                        Self::record(&mut next, ip, now + self.interval);
                    }
                    return Ok(good);
                }
            }
        };
        tokio::time::sleep_until(at).await;
        let good = matches();
        if !good {
            let mut next = self.next.lock().unwrap_or_else(|p| p.into_inner());
            Self::record(&mut next, ip, Instant::now() + self.interval);
        }
        Ok(good)
    }

    /// `ip`'s next check waits until `until` at least.
    fn record(next: &mut HashMap<IpAddr, Instant>, ip: IpAddr, until: Instant) {
        if next.len() >= MAX_ADDRESSES && !next.contains_key(&ip) {
            let now = Instant::now();
            next.retain(|_, t| *t > now);
            if next.len() >= MAX_ADDRESSES {
                return;
            }
        }
        let slot = next.entry(ip).or_insert(until);
        *slot = (*slot).max(until);
    }
}

/// The connections that have not said hello yet, oldest first, at most `limit`: one more
/// closes the oldest, so that silent connections cannot keep a token holder out (a real
/// client says hello within a round trip of connecting).
#[derive(Debug)]
pub struct Waiting {
    limit: usize,
    queue: Mutex<VecDeque<(u64, Arc<Notify>)>>,
}

impl Waiting {
    /// At most `limit` connections waiting.
    pub fn new(limit: usize) -> Self {
        Self {
            limit: limit.max(1),
            queue: Mutex::default(),
        }
    }

    /// Adds connection `client`; the returned notice fires if it is closed to make room.
    pub fn admit(&self, client: u64) -> Arc<Notify> {
        let notice = Arc::new(Notify::new());
        let mut queue = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        while queue.len() >= self.limit {
            if let Some((_, oldest)) = queue.pop_front() {
                oldest.notify_one();
            }
        }
        queue.push_back((client, Arc::clone(&notice)));
        notice
    }

    /// Connection `client` said hello or closed.
    pub fn leave(&self, client: u64) {
        let mut queue = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        queue.retain(|(c, _)| *c != client);
    }

    /// How many are waiting.
    pub fn len(&self) -> usize {
        self.queue.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_by_content_and_length() {
        assert!(token_matches("abc", "abc"));
        assert!(!token_matches("abc", "abd"));
        assert!(!token_matches("abc", "abcd"));
        assert!(!token_matches("abc", ""));
    }

    #[test]
    fn short_tokens_are_refused() {
        assert!(check_token("x").is_err());
        assert!(check_token(&"x".repeat(MIN_TOKEN_LEN - 1)).is_err());
        assert!(check_token(&"x".repeat(MIN_TOKEN_LEN)).is_ok());
    }

    #[tokio::test(start_paused = true)]
    async fn an_address_that_guessed_wrong_waits_its_turn() {
        let t = Throttle::new(Duration::from_millis(200));
        let ip: IpAddr = [127, 0, 0, 1].into();
        let other: IpAddr = [127, 0, 0, 2].into();
        let far = Instant::now() + Duration::from_secs(60);
        let t0 = Instant::now();
        assert_eq!(t.check(ip, far, || true).await, Ok(true));
        assert_eq!(t.check(ip, far, || true).await, Ok(true));
        assert_eq!(t0.elapsed(), Duration::ZERO, "no wrong guess yet: no wait");
        assert_eq!(t.check(ip, far, || false).await, Ok(false));
        // Then one check per 200 ms, right or wrong; another address does not wait.
        for i in 1..=5u32 {
            assert_eq!(t.check(ip, far, || i % 2 == 0).await, Ok(i % 2 == 0));
            assert_eq!(t0.elapsed(), Duration::from_millis(200) * i);
        }
        let before = Instant::now();
        assert_eq!(t.check(other, far, || false).await, Ok(false));
        assert_eq!(before.elapsed(), Duration::ZERO);
        // A turn beyond the deadline is refused at once, with the wait, and nothing checked.
        let wait = t.check(ip, Instant::now(), || panic!("checked")).await.unwrap_err();
        assert!(wait > Duration::ZERO && wait <= Duration::from_millis(200), "{wait:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn a_burst_of_guesses_from_a_new_address_is_checked_one_at_a_time() {
        let t = Arc::new(Throttle::new(Duration::from_millis(200)));
        let ip: IpAddr = [10, 1, 2, 3].into();
        let far = Instant::now() + Duration::from_secs(60);
        let t0 = Instant::now();
        let guesses: Vec<_> = (0..10)
            .map(|_| {
                let t = Arc::clone(&t);
                tokio::spawn(async move {
                    t.check(ip, far, || false).await.unwrap();
                    t0.elapsed()
                })
            })
            .collect();
        let mut at = Vec::new();
        for g in guesses {
            at.push(g.await.unwrap());
        }
        at.sort();
        let want: Vec<Duration> = (0..10).map(|i| Duration::from_millis(200) * i).collect();
        assert_eq!(at, want);
    }

    #[test]
    fn one_more_waiting_closes_the_oldest() {
        let w = Waiting::new(2);
        let a = w.admit(1);
        let _b = w.admit(2);
        assert_eq!(w.len(), 2);
        let _c = w.admit(3);
        assert_eq!(w.len(), 2);
        // `a` was told (a stored permit: the next wait returns at once).
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        rt.block_on(async {
            tokio::time::timeout(Duration::from_millis(100), a.notified())
                .await
                .expect("the oldest was closed");
        });
        w.leave(2);
        w.leave(3);
        assert!(w.is_empty());
    }
}
