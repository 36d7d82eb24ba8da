//! Per-layer-family timers of the CPU forward pass (`rsnet bench network --profile`).
//!
//! Off unless [`start`] was called on the thread that runs the forward pass: then every
//! [`enter`] closes the running family's wall time and starts the next, and every GEMM adds
//! its useful multiply-adds (rows whose output is kept) to the running family. The state is
//! thread-local, so concurrent engines on other threads are not counted; a forward pass that
//! runs images on several threads profiles each on its own ([`isolated`]) and [`merge`]s.

use std::cell::{Cell, RefCell};
use std::time::Instant;

/// The layer families the profile reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// 7×7 stride-2 conv (im2col) and the 3×3 max pool.
    Stem,
    /// Dense layers' BN+ReLU and 1×1 bottleneck convs.
    Dense1x1,
    /// Dense layers' 3×3 convs.
    Dense3x3,
    /// The transition (BN+ReLU, 2×2 average pool, 1×1 conv) and x_f's statistics.
    Transition,
    /// The two valid 3×3 reduce convs.
    Reduce,
    /// The first fully connected layer.
    Fc1,
    /// The second fully connected layer.
    Fc2,
    /// Terrain and friction heads, GELU and softmax.
    Heads,
}

impl Family {
    /// Every family, in network order.
    pub const ALL: [Family; 8] = [
        Family::Stem,
        Family::Dense1x1,
        Family::Dense3x3,
        Family::Transition,
        Family::Reduce,
        Family::Fc1,
        Family::Fc2,
        Family::Heads,
    ];

    /// Short name for tables.
    pub fn name(self) -> &'static str {
        [
            "stem",
            "dense 1x1",
            "dense 3x3",
            "transitions",
            "reduce",
            "fc1",
            "fc2",
            "heads",
        ][self as usize]
    }
}

/// Accumulated time and work per family.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    /// Seconds per family, indexed by `Family as usize`.
    pub seconds: [f64; 8],
    /// Floating-point operations (2 per multiply-add) per family.
    pub flops: [f64; 8],
}

thread_local! {
    static ACC: RefCell<Option<Profile>> = const { RefCell::new(None) };
    static CURRENT: Cell<Option<(Family, Instant)>> = const { Cell::new(None) };
}

/// Starts (or restarts) profiling on this thread, from zero.
pub fn start() {
    ACC.with(|a| *a.borrow_mut() = Some(Profile::default()));
    CURRENT.with(|c| c.set(None));
}

/// Stops profiling on this thread and returns what was gathered.
pub fn stop() -> Profile {
    close();
    ACC.with(|a| a.borrow_mut().take()).unwrap_or_default()
}

fn on() -> bool {
    ACC.with(|a| a.borrow().is_some())
}

/// Whether this thread is profiling.
pub(crate) fn active() -> bool {
    on()
}

/// Runs `f` under a fresh profile of its own on this thread and returns what it gathered;
/// this thread's running profile (if any) is set aside meanwhile and left as it was.
pub(crate) fn isolated<R>(f: impl FnOnce() -> R) -> (R, Profile) {
    let acc = ACC.with(|a| a.borrow_mut().take());
    let cur = CURRENT.with(|c| c.take());
    start();
    let r = f();
    let p = stop();
    ACC.with(|a| *a.borrow_mut() = acc);
    CURRENT.with(|c| c.set(cur));
    (r, p)
}

/// Adds `p` (gathered on another thread) to this thread's profile, its seconds times
/// `time_scale`: `1/threads` for threads that ran side by side, so that the families' times
/// still add up to the wall time.
pub(crate) fn merge(p: &Profile, time_scale: f64) {
    ACC.with(|a| {
        if let Some(acc) = a.borrow_mut().as_mut() {
            for f in 0..acc.seconds.len() {
                acc.seconds[f] += p.seconds[f] * time_scale;
                acc.flops[f] += p.flops[f];
            }
        }
    });
}

/// Ends the running family (if any) and starts `f`.
pub(crate) fn enter(f: Family) {
    if on() {
        close();
        CURRENT.with(|c| c.set(Some((f, Instant::now()))));
    }
}

/// Ends the running family.
pub(crate) fn close() {
    if let Some((f, t)) = CURRENT.with(|c| c.take()) {
        let dt = t.elapsed().as_secs_f64();
        ACC.with(|a| {
            if let Some(p) = a.borrow_mut().as_mut() {
                p.seconds[f as usize] += dt;
            }
        });
    }
}

/// Adds a GEMM of `m` rows (those `kept` says are kept), `n` columns and depth `k`.
pub(crate) fn count_gemm(m: usize, n: usize, k: usize, kept: &dyn Fn(usize) -> bool) {
    if !on() {
        return;
    }
    let Some((f, _)) = CURRENT.with(|c| c.get()) else {
        return;
    };
    let kept = (0..m).filter(|&r| kept(r)).count();
    ACC.with(|a| {
        if let Some(p) = a.borrow_mut().as_mut() {
            p.flops[f as usize] += 2.0 * (kept * n * k) as f64;
        }
    });
}
