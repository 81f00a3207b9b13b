//! Bounded memory per connection: a 4 GB length prefix is refused without
//! allocating, and a flood of bytes never grows the frame buffer. Counted by
//! a global allocator (allocations made by this test's thread only).
#![allow(unsafe_code)] // a GlobalAlloc implementation is unsafe by definition

mod common;

use common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use teleop_protocol::frame::{FrameDecoder, MAX_FRAME};
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Connection, Event};
use teleop_protocol::{CloseCode, ProtocolError};

struct Counting;

static BYTES: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator unchanged, only counting bytes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            BYTES.fetch_add(layout.size(), Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            BYTES.fetch_add(new_size, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocated_by(f: impl FnOnce()) -> usize {
    let before = BYTES.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    BYTES.load(Ordering::SeqCst) - before
}

#[test]
fn a_4_gb_length_prefix_is_refused_without_allocating() {
    let mut d = FrameDecoder::new();
    let cap = d.capacity();
    let bytes = allocated_by(|| {
        d.push(&u32::MAX.to_le_bytes());
        assert!(matches!(
            d.next_payload(),
            Err(ProtocolError::FrameTooLarge { len: u32::MAX, .. })
        ));
    });
    assert_eq!(bytes, 0, "the decoder allocated {bytes} bytes");
    assert_eq!(d.capacity(), cap);
    // A connection in every state before the channel closes on it too, and
    // allocates only its close notice and its event queue (a few events,
    // each the size of a state frame with its scheme data: 1.1 kB in all,
    // bounded here at 2 kB, against the 4 GB announced).
    for role in [Role::Leader, Role::Follower] {
        let mut c = match role {
            Role::Leader => Connection::server(cfg(role, AuthMode::Keyed), EL, PUZZLE, 0),
            Role::Follower => Connection::client(cfg(role, AuthMode::Keyed), EF, 0),
        };
        let bytes = allocated_by(|| c.handle_bytes(&[0xff, 0xff, 0xff, 0xff, 1, 2, 3], 0));
        println!("{role:?}: 4 GB prefix refused after allocating {bytes} bytes");
        assert!(bytes < 2048, "{role:?}: {bytes} bytes");
        let evs = events(&mut c);
        assert_eq!(closed_code(&evs), Some(CloseCode::ProtocolViolation));
    }
}

#[test]
fn a_flood_of_bytes_never_grows_the_frame_buffer() {
    // 1 MiB of well-framed junk in one call to a live session.
    let (mut l, mut f) = pair();
    events(&mut l);
    let junk = teleop_protocol::frame::encode(&[0xAB; 100]);
    let flood: Vec<u8> = junk.iter().copied().cycle().take(1 << 20).collect();
    f.handle_bytes(&flood, 1);
    assert!(f.buffered() <= 2 * MAX_FRAME, "{}", f.buffered());
    let evs = events(&mut f);
    assert!(evs.contains(&Event::Rejected(ProtocolError::BadMac)));
    assert_eq!(closed_code(&evs), Some(CloseCode::TooManyRejected));
}
