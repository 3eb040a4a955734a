//! A no_std consumer of oswm-infer and oswm-env (see Cargo.toml): loads a model from
//! bytes, encodes a context and steps once, and steps CartPole, through C ABI entry points.
#![no_std]

extern crate alloc;

use core::alloc::{GlobalAlloc, Layout};
use oswm_infer::{
    ActionSpace, Context, Model, NeverTerminates, Simulator, SimulatorOptions, Transitions,
};

/// A bump allocator over a static arena: enough for the check, no std needed.
struct Bump;

const ARENA: usize = 1 << 20;
static mut HEAP: [u8; ARENA] = [0; ARENA];
static NEXT: core::sync::atomic::AtomicUsize = core::sync::atomic::AtomicUsize::new(0);

// SAFETY: hands out disjoint, aligned ranges of a static arena and never reuses them.
unsafe impl GlobalAlloc for Bump {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let mut start = NEXT.load(core::sync::atomic::Ordering::Relaxed);
        loop {
            let aligned = (start + layout.align() - 1) & !(layout.align() - 1);
            let end = aligned + layout.size();
            if end > ARENA {
                return core::ptr::null_mut();
            }
            match NEXT.compare_exchange(
                start,
                end,
                core::sync::atomic::Ordering::SeqCst,
                core::sync::atomic::Ordering::Relaxed,
            ) {
                // SAFETY: `aligned..end` lies inside the arena and was handed to no one else.
                Ok(_) => return unsafe { core::ptr::addr_of_mut!(HEAP).cast::<u8>().add(aligned) },
                Err(now) => start = now,
            }
        }
    }
    unsafe fn dealloc(&self, _: *mut u8, _: Layout) {}
}

#[global_allocator]
static ALLOCATOR: Bump = Bump;

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Loads `len` bytes of a model, encodes a 3-transition context, steps once; returns the
/// reward, or NaN on any error.
///
/// # Safety
/// `bytes` must point to `len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn oswm_step_once(bytes: *const u8, len: usize) -> f32 {
    // SAFETY: the caller guarantees `bytes` points to `len` readable bytes.
    let data = unsafe { core::slice::from_raw_parts(bytes, len) };
    let run = || -> Result<f32, oswm_infer::Error> {
        let model = Model::from_safetensors(data)?;
        let mut tr = Transitions::new(1, ActionSpace::Continuous { dims: 1 })?;
        tr.push(&[0.0], &[1.0], &[1.0], 0.0, true)?;
        tr.push(&[1.0], &[1.0], &[2.0], 1.0, false)?;
        tr.push(&[2.0], &[-1.0], &[1.0], 0.0, false)?;
        let ctx = Context::encode(&model, &tr)?;
        let mut sim = Simulator::new(
            &model,
            &ctx,
            NeverTerminates,
            SimulatorOptions {
                max_steps: 5,
                round_states: false,
            },
        )?;
        sim.reset(&[0.5])?;
        Ok(sim.step(&[1.0])?.reward)
    };
    run().unwrap_or(f32::NAN)
}

/// Steps CartPole once from a fixed state; returns the new cart position.
#[no_mangle]
pub extern "C" fn oswm_cartpole_step() -> f64 {
    use oswm_env::Env;
    let mut env = oswm_env::CartPole::default();
    if env.set_state(&[0.0, 0.1, 0.02, -0.1], 0).is_err() {
        return f64::NAN;
    }
    match env.step(&[1.0]) {
        Ok(_) => env.state()[0],
        Err(_) => f64::NAN,
    }
}

/// A uniform draw from oswm-rng's stream for a seed and a path (the prior's and PPO's
/// random numbers, without std).
#[no_mangle]
pub extern "C" fn oswm_rng_uniform(seed: u64, path: u64) -> f64 {
    oswm_rng::Rng::new(seed, &[path]).uniform()
}
