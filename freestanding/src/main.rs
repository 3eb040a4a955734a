//! The engine with no operating-system services but two system calls: no libc, no C
//! runtime, a fixed static arena as the only heap. It loads the fixture model and two
//! fixture context snapshots embedded in the executable (the context without and with the
//! closed-form linear baseline), predicts the fixture queries one by one against each and
//! compares them with the golden outputs (`fixtures/expected.csv`, `expected-linear.csv`:
//! the trainer's forward), steps the simulator, and prints the heap it needed and the
//! allocations its step loops made (none). Exit status 0 only when every check holds.
#![no_std]
#![no_main]
// This crate defines `memcpy` and friends: LLVM must not turn their loops into calls
// to themselves.
#![no_builtins]

extern crate alloc;

use core::alloc::{GlobalAlloc, Layout};
use core::fmt::Write;
use core::sync::atomic::{AtomicUsize, Ordering};
use oswm_infer::{Context, Model, NeverTerminates, Simulator, SimulatorOptions, Workspace};
use oswm_infer::{Predictions, Queries};
use talc::source::Claim;
use talc::TalcLock;

static MODEL: &[u8] = include_bytes!("../../fixtures/tiny.safetensors");
static SNAPSHOT: &[u8] = include_bytes!("../../fixtures/tiny-context.snapshot");
static QUERIES: &str = include_str!("../../fixtures/queries.csv");
static EXPECTED: &str = include_str!("../../fixtures/expected.csv");
/// The same context encoded with the closed-form baseline (linear), and the trainer's
/// forward with that fit.
static SNAPSHOT_LINEAR: &[u8] = include_bytes!("../../fixtures/tiny-context-linear.snapshot");
static EXPECTED_LINEAR: &str = include_str!("../../fixtures/expected-linear.csv");

/// Bytes of the arena: the smallest multiple of 8 KiB this run works in (144 KiB runs
/// out; the live bytes peak at about 113 KB, talc needs the rest for its bookkeeping and
/// for fragmentation).
const ARENA_BYTES: usize = 152 << 10;
/// Largest |engine - golden| accepted, as the golden tests accept.
const TOLERANCE: f32 = 1e-5;
/// Simulator steps of the allocation check.
const STEPS: usize = 200;

// ---------------------------------------------------------------- system calls (Linux x86-64)

const SYS_WRITE: usize = 1;
const SYS_EXIT_GROUP: usize = 231;

fn write_stdout(bytes: &[u8]) {
    let mut rest = bytes;
    while !rest.is_empty() {
        let n: isize;
        // SAFETY: write(1, ptr, len) reads `len` bytes of a live slice; the kernel clobbers
        // only rcx and r11, declared here.
        unsafe {
            core::arch::asm!(
                "syscall",
                inlateout("rax") SYS_WRITE as isize => n,
                in("rdi") 1usize,
                in("rsi") rest.as_ptr(),
                in("rdx") rest.len(),
                lateout("rcx") _,
                lateout("r11") _,
                options(nostack),
            );
        }
        if n <= 0 {
            return;
        }
        rest = &rest[n as usize..];
    }
}

fn exit(code: i32) -> ! {
    // SAFETY: exit_group never returns.
    unsafe {
        core::arch::asm!(
            "syscall",
            in("rax") SYS_EXIT_GROUP,
            in("rdi") code as isize,
            options(noreturn, nostack),
        );
    }
}

// The process entry: the kernel leaves rsp 16-byte aligned at argc; `call` then pushes
// the return address, so `run` starts with the alignment the C ABI promises.
core::arch::global_asm!(
    ".globl _start",
    "_start:",
    "xor ebp, ebp",
    "and rsp, -16",
    "call {run}",
    "ud2",
    run = sym run,
);

// ---------------------------------------------------------------- memory

/// The arena, handed to talc on the first allocation.
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];

/// talc over the arena, counting the bytes live, their peak and every allocation.
struct Counted {
    talc: TalcLock<spinning_top::RawSpinlock, Claim>,
}

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let now = LIVE.fetch_add(n, Ordering::Relaxed) + n;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call forwards to talc unchanged; the counters only observe sizes.
unsafe impl GlobalAlloc for Counted {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: forwarded as received.
        unsafe { self.talc.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { self.talc.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        grew(new_size);
        // SAFETY: forwarded as received.
        unsafe { self.talc.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static HEAP: Counted = Counted {
    // SAFETY: the arena is used by this allocator alone.
    talc: TalcLock::new(unsafe { Claim::array(&raw mut ARENA) }),
};

// Without libc, the compiler's calls to these have to land somewhere. Byte loops: the
// engine copies little (the cache is read in place), and `no_builtins` keeps LLVM from
// rewriting them into calls to themselves.

/// # Safety
/// The C contract: `n` bytes readable at `src`, writable at `dst`, not overlapping.
#[no_mangle]
pub unsafe extern "C" fn memcpy(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
    for i in 0..n {
        // SAFETY: in bounds by the caller's contract.
        unsafe { *dst.add(i) = *src.add(i) };
    }
    dst
}

/// # Safety
/// The C contract: `n` bytes readable at `src`, writable at `dst`.
#[no_mangle]
pub unsafe extern "C" fn memmove(dst: *mut u8, src: *const u8, n: usize) -> *mut u8 {
    if (dst as usize) < (src as usize) {
        for i in 0..n {
            // SAFETY: in bounds by the caller's contract; forward order is safe here.
            unsafe { *dst.add(i) = *src.add(i) };
        }
    } else {
        for i in (0..n).rev() {
            // SAFETY: in bounds by the caller's contract; backward order is safe here.
            unsafe { *dst.add(i) = *src.add(i) };
        }
    }
    dst
}

/// # Safety
/// The C contract: `n` bytes writable at `dst`.
#[no_mangle]
pub unsafe extern "C" fn memset(dst: *mut u8, value: i32, n: usize) -> *mut u8 {
    for i in 0..n {
        // SAFETY: in bounds by the caller's contract.
        unsafe { *dst.add(i) = value as u8 };
    }
    dst
}

/// # Safety
/// The C contract: `n` bytes readable at `a` and at `b`.
#[no_mangle]
pub unsafe extern "C" fn memcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
    for i in 0..n {
        // SAFETY: in bounds by the caller's contract.
        let (x, y) = unsafe { (*a.add(i), *b.add(i)) };
        if x != y {
            return x as i32 - y as i32;
        }
    }
    0
}

/// # Safety
/// The C contract: `n` bytes readable at `a` and at `b`.
#[no_mangle]
pub unsafe extern "C" fn bcmp(a: *const u8, b: *const u8, n: usize) -> i32 {
    // SAFETY: the same contract.
    unsafe { memcmp(a, b, n) }
}

// The precompiled `alloc` carries unwinding tables that name these two; with
// `panic = "abort"` nothing ever unwinds, so they are never called.

/// Never called (panics abort).
#[no_mangle]
pub extern "C" fn _Unwind_Resume() -> ! {
    exit(134)
}

/// Never called (panics abort).
#[no_mangle]
pub extern "C" fn rust_eh_personality() {}

// ---------------------------------------------------------------- output

/// A fixed line buffer for `write!`.
struct Line {
    buf: [u8; 256],
    len: usize,
}

impl Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let n = s.len().min(self.buf.len() - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

fn print(args: core::fmt::Arguments<'_>) {
    let mut line = Line {
        buf: [0; 256],
        len: 0,
    };
    let _ = line.write_fmt(args);
    write_stdout(&line.buf[..line.len]);
}

macro_rules! say {
    ($($t:tt)*) => { print(format_args!($($t)*)) };
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    say!("panic: {}\n", info.message());
    exit(101)
}

// ---------------------------------------------------------------- the run

/// The numbers of CSV line `line` (after the header) into `out`; how many there were.
fn row(text: &str, line: usize, out: &mut [f32]) -> usize {
    let Some(l) = text.lines().nth(line + 1) else {
        return 0;
    };
    let mut n = 0;
    for (slot, field) in out.iter_mut().zip(l.trim().split(',')) {
        *slot = field.parse().unwrap_or(f32::NAN);
        n += 1;
    }
    n
}

extern "C" fn run() -> ! {
    let model = match Model::from_safetensors(MODEL) {
        Ok(m) => m,
        Err(e) => {
            say!("model: {e}\n");
            exit(1)
        }
    };
    let mut ok = true;
    for (name, snapshot, expected) in [
        ("no baseline", SNAPSHOT, EXPECTED),
        ("linear baseline", SNAPSHOT_LINEAR, EXPECTED_LINEAR),
    ] {
        ok &= check(&model, name, snapshot, expected);
    }
    say!(
        "heap: peak {} bytes live of the {ARENA_BYTES}-byte arena, {} allocations in all\n",
        PEAK.load(Ordering::Relaxed),
        ALLOCATIONS.load(Ordering::Relaxed)
    );
    say!("{}\n", if ok { "ok" } else { "FAILED" });
    exit(if ok { 0 } else { 1 })
}

/// Loads `snapshot`, predicts the fixture queries one by one against `expected`, steps
/// the simulator and counts its allocations; whether every check held.
fn check(model: &Model, name: &str, snapshot: &[u8], expected: &str) -> bool {
    say!("{name}:\n");
    let ctx = match Context::from_snapshot(model, snapshot) {
        Ok(c) => c,
        Err(e) => {
            say!("snapshot: {e}\n");
            exit(1)
        }
    };
    let ds = ctx.state_dims();
    let mut ws = Workspace::with_capacity(model, &ctx, 1);
    let (mut q, mut want) = ([0.0f32; 8], [0.0f32; 8]);
    let (mut worst, mut rows) = (0.0f32, 0usize);
    say!("ns0,ns1,ns2,r\n");
    while row(QUERIES, rows, &mut q) == ds + 1 {
        let (mut ns, mut r) = ([0.0f32; 3], [0.0f32; 1]);
        if let Err(e) = ws.predict(
            model,
            &ctx,
            Queries::new(&q[..ds], &q[ds..ds + 1]),
            Predictions::new(&mut ns, &mut r),
        ) {
            say!("query {rows}: {e}\n");
            exit(1)
        }
        say!("{},{},{},{}\n", ns[0], ns[1], ns[2], r[0]);
        if row(expected, rows, &mut want) != 4 {
            say!("expected.csv has no row {rows}\n");
            exit(1)
        }
        for (a, b) in ns.iter().chain(&r).zip(&want) {
            let d = (a - b).abs();
            worst = if d.is_nan() {
                f32::INFINITY
            } else {
                worst.max(d)
            };
        }
        rows += 1;
    }

    // The simulator from the context's first episode start, a fixed action pattern.
    let options = SimulatorOptions {
        max_steps: STEPS,
        round_states: false,
    };
    let mut sim = match Simulator::new(model, &ctx, NeverTerminates, options) {
        Ok(s) => s,
        Err(e) => {
            say!("simulator: {e}\n");
            exit(1)
        }
    };
    let start = [
        ctx.episode_start(0)[0],
        ctx.episode_start(0)[1],
        ctx.episode_start(0)[2],
    ];
    let _ = sim.reset(&start);
    let _ = sim.step(&[0.0]); // the first step sizes the simulator's workspace
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut finite = true;
    let mut reward_sum = 0.0f32;
    for t in 1..STEPS {
        let a = [if t % 4 < 2 { 0.5 } else { -0.5 }];
        match sim.step(&a) {
            Ok(step) => {
                reward_sum += step.reward;
                finite &= step.reward.is_finite() && sim.state().iter().all(|v| v.is_finite());
            }
            Err(e) => {
                say!("step {t}: {e}\n");
                exit(1)
            }
        }
    }
    let in_loop = ALLOCATIONS.load(Ordering::Relaxed) - before;

    say!("queries: {rows}, largest |engine - golden| {worst:e} (tolerance {TOLERANCE:e})\n");
    say!(
        "simulator: {} steps, reward sum {reward_sum}, allocations in the step loop: {in_loop}\n",
        STEPS - 1
    );
    rows == expected.lines().count() - 1 && worst <= TOLERANCE && in_loop == 0 && finite
}
