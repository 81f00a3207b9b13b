//! The leader's admission of unauthenticated connections (`PROTOCOL.md`
//! §3.7), without I/O: how many may be pending in all and per source
//! address, which one a new connection evicts, and the per-address rate of
//! Noise handshakes (each costs the leader five X25519 operations).
//!
//! Every socket of the pre-authentication path is an entry until it is
//! closed: a handshake in progress, and a socket lingering after its close
//! (draining until the peer's FIN). When a limit is reached the *least
//! advanced* entry is evicted: a lingering socket first, then the handshake
//! with the fewest steps done ([`Connection::handshake_step`]), the oldest of
//! equals. An idle connection has done no step, an honest follower sends its
//! Hello and its Noise message at once, so a flood of idle or slow
//! connections, even from the follower's own address, evicts only its own.
//!
//! [`Connection::handshake_step`]: teleop_protocol::session::Connection::handshake_step

use std::collections::HashMap;
use std::net::IpAddr;
use tokio::sync::oneshot;

/// The limits, from `[leader_daemon]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Entries (pending handshakes and lingering sockets) in all.
    pub max_pending: usize,
    /// Entries per source address ([`Source`]).
    pub max_pending_per_source: usize,
    /// Noise handshakes a source may start per second (the bucket's refill).
    pub rate_per_s: f64,
    /// ... and at once (the bucket's size).
    pub burst: f64,
}

/// Where connections come from: an IPv4 address, or an IPv6 /64 (one host
/// commonly holds a whole /64, so counting single IPv6 addresses would not
/// limit it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Source(IpAddr);

impl Source {
    /// The source of a peer address.
    pub fn of(ip: IpAddr) -> Self {
        match ip {
            IpAddr::V4(_) => Self(ip),
            IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
                Some(v4) => Self(IpAddr::V4(v4)),
                None => {
                    let s = v6.segments();
                    Self(IpAddr::V6(std::net::Ipv6Addr::new(
                        s[0], s[1], s[2], s[3], 0, 0, 0, 0,
                    )))
                }
            },
        }
    }
}

impl core::fmt::Display for Source {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.0 {
            IpAddr::V4(a) => write!(f, "{a}"),
            IpAddr::V6(a) => write!(f, "{a}/64"),
        }
    }
}

/// One pending handshake or lingering socket.
struct Entry {
    source: Source,
    /// Handshake steps done; `None` once lingering (less than any step).
    step: Option<u8>,
    /// Fired (or dropped) to evict: the task closes its socket at once.
    evict: oneshot::Sender<()>,
}

/// A token bucket per source.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at_us: u64,
}

/// What [`Admission::admit`] decided.
pub struct Admitted {
    /// The new entry's id.
    pub id: u64,
    /// Completes (with an error) when the entry is evicted.
    pub evicted: oneshot::Receiver<()>,
    /// Entries evicted to make room, with what they were.
    pub evictions: Vec<Eviction>,
}

/// An entry evicted to make room.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Eviction {
    /// Its id.
    pub id: u64,
    /// A handshake with this many steps done, or `None` for a lingering socket.
    pub step: Option<u8>,
}

/// The table of entries and buckets.
pub struct Admission {
    limits: Limits,
    next: u64,
    entries: HashMap<u64, Entry>,
    buckets: HashMap<Source, Bucket>,
}

impl Admission {
    /// An empty table (limits below 1 are taken as 1).
    pub fn new(limits: Limits) -> Self {
        Self {
            limits: Limits {
                max_pending: limits.max_pending.max(1),
                max_pending_per_source: limits.max_pending_per_source.max(1),
                rate_per_s: limits.rate_per_s.max(0.0),
                burst: limits.burst.max(1.0),
            },
            next: 0,
            entries: HashMap::new(),
            buckets: HashMap::new(),
        }
    }

    /// Entries held (pending handshakes and lingering sockets).
    #[cfg(test)]
    fn len(&self) -> usize {
        self.entries.len()
    }

    /// Entries held for `source`.
    pub fn held_for(&self, source: Source) -> usize {
        self.entries.values().filter(|e| e.source == source).count()
    }

    /// Admit a new connection from `source`, evicting the least advanced
    /// entries (of this source when it is at its own limit, of all otherwise)
    /// until both limits hold.
    pub fn admit(&mut self, source: Source) -> Admitted {
        let mut evictions = Vec::new();
        loop {
            let own = self.held_for(source) >= self.limits.max_pending_per_source;
            let all = self.entries.len() >= self.limits.max_pending;
            if !own && !all {
                break;
            }
            let victim = self
                .entries
                .iter()
                .filter(|(_, e)| !own || e.source == source)
                // lingering (None) < any step; the oldest (lowest id) of equals
                .min_by_key(|(id, e)| (e.step, **id))
                .map(|(id, e)| (*id, e.step));
            let Some((id, step)) = victim else { break };
            if let Some(e) = self.entries.remove(&id) {
                // Its task may have ended already: then there is no one to tell.
                let _ended = e.evict.send(());
            }
            evictions.push(Eviction { id, step });
        }
        self.next += 1;
        let (evict, evicted) = oneshot::channel();
        self.entries.insert(
            self.next,
            Entry {
                source,
                step: Some(0),
                evict,
            },
        );
        Admitted {
            id: self.next,
            evicted,
            evictions,
        }
    }

    /// The handshake `id` has done `step` steps.
    pub fn progress(&mut self, id: u64, step: u8) {
        if let Some(e) = self.entries.get_mut(&id) {
            if e.step.is_some() {
                e.step = Some(step);
            }
        }
    }

    /// The handshake `id` ended and its socket lingers; returns whether it is
    /// still held (not evicted meanwhile).
    pub fn linger(&mut self, id: u64) -> bool {
        self.entries.get_mut(&id).map(|e| e.step = None).is_some()
    }

    /// `id`'s socket is closed, or handed to the session: it no longer counts.
    pub fn done(&mut self, id: u64) {
        self.entries.remove(&id);
    }

    /// Take one token of `source`'s bucket at `now_us` for a Noise handshake;
    /// `false` when the source is over its rate.
    pub fn charge(&mut self, source: Source, now_us: u64) -> bool {
        let Limits {
            rate_per_s, burst, ..
        } = self.limits;
        if self.buckets.len() > 4 * self.limits.max_pending.max(256) {
            // Forget the sources whose bucket has refilled: they are as new.
            self.buckets.retain(|_, b| {
                b.tokens + now_us.saturating_sub(b.at_us) as f64 * 1e-6 * rate_per_s < burst
            });
        }
        let b = self.buckets.entry(source).or_insert(Bucket {
            tokens: burst,
            at_us: now_us,
        });
        let dt = now_us.saturating_sub(b.at_us) as f64 * 1e-6;
        b.tokens = (b.tokens + dt * rate_per_s).min(burst);
        b.at_us = now_us;
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(all: usize, per: usize) -> Admission {
        Admission::new(Limits {
            max_pending: all,
            max_pending_per_source: per,
            rate_per_s: 10.0,
            burst: 2.0,
        })
    }

    fn ip(last: u8) -> Source {
        Source::of(IpAddr::from([10, 0, 0, last]))
    }

    #[test]
    fn a_flood_of_idle_connections_evicts_only_idle_ones_even_from_the_same_address() {
        let mut t = table(16, 8);
        let honest = t.admit(ip(1));
        t.progress(honest.id, 2); // Hello and Noise message received
        let mut evicted = Vec::new();
        for _ in 0..10_000 {
            let a = t.admit(ip(1));
            evicted.extend(a.evictions);
        }
        assert_eq!(t.held_for(ip(1)), 8);
        assert!(evicted
            .iter()
            .all(|e| e.id != honest.id && e.step == Some(0)));
        assert!(!evicted.is_empty());
        // the honest handshake's eviction signal never fired
        let mut rx = honest.evicted;
        assert!(matches!(
            rx.try_recv(),
            Err(oneshot::error::TryRecvError::Empty)
        ));
    }

    #[test]
    fn lingering_sockets_count_and_go_first_then_the_oldest_of_the_least_advanced() {
        let mut t = table(3, 3);
        let a = t.admit(ip(1));
        let b = t.admit(ip(2));
        let c = t.admit(ip(3));
        t.progress(a.id, 3);
        t.progress(c.id, 3);
        assert!(t.linger(a.id));
        assert_eq!(t.len(), 3, "a lingering socket still counts");
        let d = t.admit(ip(4));
        assert_eq!(
            d.evictions,
            vec![Eviction {
                id: a.id,
                step: None
            }]
        );
        let e = t.admit(ip(5));
        assert_eq!(
            e.evictions,
            vec![Eviction {
                id: b.id,
                step: Some(0)
            }]
        );
        let f = t.admit(ip(6));
        assert_eq!(f.evictions[0].id, d.id, "oldest of the idle ones");
        assert!(!t.linger(a.id), "already evicted");
        t.done(c.id);
        assert_eq!(t.len(), 2);
    }

    #[test]
    fn another_address_is_never_evicted_for_an_address_at_its_own_limit() {
        let mut t = table(16, 2);
        let other = t.admit(ip(9));
        for _ in 0..100 {
            assert!(t.admit(ip(1)).evictions.iter().all(|e| e.id != other.id));
        }
        assert_eq!(t.len(), 3);
    }

    #[test]
    fn the_handshake_rate_is_per_source_with_a_burst() {
        let mut t = table(16, 8);
        assert!(t.charge(ip(1), 0) && t.charge(ip(1), 0));
        assert!(!t.charge(ip(1), 0), "burst of 2 spent");
        assert!(t.charge(ip(2), 0), "another source is not affected");
        assert!(!t.charge(ip(1), 50_000), "0.5 token after 50 ms at 10/s");
        assert!(t.charge(ip(1), 150_000));
    }

    #[test]
    fn ipv6_counts_per_64_and_mapped_ipv4_as_ipv4() {
        let a: IpAddr = "2001:db8:1:2::1".parse().unwrap();
        let b: IpAddr = "2001:db8:1:2:ffff::9".parse().unwrap();
        let c: IpAddr = "2001:db8:1:3::1".parse().unwrap();
        assert_eq!(Source::of(a), Source::of(b));
        assert_ne!(Source::of(a), Source::of(c));
        let m: IpAddr = "::ffff:10.0.0.1".parse().unwrap();
        assert_eq!(Source::of(m), ip(1));
        assert_eq!(Source::of(a).to_string(), "2001:db8:1:2::/64");
    }
}
