//! The force terms of a sub-step, each a function of the [`Model`] and the [`State`] writing
//! into the [`Work`]: the bond forces (PMB by the half-stencil or compact kernel, or the full
//! gather kept as the test oracle; LPS in two passes), pair damping, contact, the fluid's load,
//! body force, global damping and prescribed tractions; and what the sub-step does around them
//! (ghost motion, the padded mirrors). The bond passes are the only ones that write the state:
//! the bonds they break.

use crate::bond::CHUNK;
use crate::material::{lps, pmb, pmb_half};
use crate::model::Model;
use crate::model::{Motion, PmbKernel};
use crate::schema::Model as Law;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;
use rayon::prelude::*;

/// Whether the forces read the padded mirrors of u and v (every model and kernel but the
/// compact PMB kernel without pair damping). The mirrors are current only inside
/// [`compute_forces`], which syncs them first where they are read; nothing else reads them
/// (the observers build their own from the state, see `view`).
pub(crate) fn reads_pads(model: &Model) -> bool {
    !(model.mat.model == Law::Pmb
        && model.kernel == PmbKernel::Compact
        && model.terms.pair_damping == 0.0)
}

/// Copies u (and v when damping is on) into their padded mirrors.
fn sync_padded(model: &Model, state: &State, work: &mut Work) {
    // Allocated on first use: a body whose terms never read them (the compact kernel without
    // pair damping) never holds them (about 50 MB for the thesis case's fibre block).
    let npad = pmb::padded_len(&model.lat);
    for d in 0..3 {
        if work.u_pad[d].len() != npad {
            work.u_pad[d] = vec![0.0; npad];
        }
    }
    for d in 0..3 {
        pad_into(model, &state.u[d], &mut work.u_pad[d]);
        if !work.v_pad[d].is_empty() {
            pad_into(model, &state.v[d], &mut work.v_pad[d]);
        }
    }
}

/// Copies a compact particle array into its padded mirror (run by run; the padding is left
/// as it is).
pub(crate) fn pad_into(model: &Model, compact: &[f64], padded: &mut [f64]) {
    for sg in &model.lat.segments {
        let (a, n) = (sg.start, sg.len);
        copy_run(&mut padded[sg.pad_start..][..n], &compact[a..][..n]);
    }
}

/// Ramp factor min(t / ramp, 1) (1 when ramp = 0).
fn ramp_factor(t: f64, ramp: f64) -> f64 {
    if ramp > 0.0 { (t / ramp).min(1.0) } else { 1.0 }
}

/// Puts the ghost particles where their boundary region prescribes at time `t`.
pub(crate) fn apply_ghosts(model: &Model, state: &mut State, t: f64) {
    for i in 0..model.ghosts.len() {
        let c = model.ghosts[i];
        if let Motion::Ghost(r) = model.motion[c] {
            let b = &model.terms.boundary[r];
            let (u, v) = match (b.displacement, b.velocity) {
                (Some(d), _) => {
                    // Smooth ramp u = d (1 − cos(π t/T))/2 for t < T: starts at rest.
                    let (f, rate) = if b.ramp_time > 0.0 && t < b.ramp_time {
                        let w = std::f64::consts::PI / b.ramp_time;
                        (0.5 * (1.0 - (w * t).cos()), 0.5 * w * (w * t).sin())
                    } else {
                        (1.0, 0.0)
                    };
                    (d.map(|x| x * f), d.map(|x| x * rate))
                }
                (None, Some(vel)) => (vel.map(|x| x * t), vel),
                (None, None) => ([0.0; 3], [0.0; 3]),
            };
            for d in 0..3 {
                state.u[d][c] = u[d];
                state.v[d][c] = v[d];
            }
        }
    }
}

/// Evaluates all force densities at the current (synced) state and sets a = F / ρ.
/// Returns the bonds broken (only when `may_break` and fracture is on). `kick` = Some(h):
/// Verlet's closing half kick V += h A; with it, `open_next` = Some(dt): the next sub-step's
/// opening half kick and drift too, V += h A and U += dt V (done where the tractions do not
/// come between; `work.opened` says whether it was).
#[allow(clippy::too_many_arguments)]
pub(crate) fn compute_forces(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    may_break: bool,
    kick: Option<f64>,
    open_next: Option<f64>,
) -> u64 {
    if reads_pads(model) {
        sync_padded(model, state, work);
    }
    let fracture = may_break && state.fracture;
    // Whatever kept internal forces there were, this evaluation's state is another's.
    work.int_fresh = false;
    // Whether the lines hold u already (taken here, whatever kernel runs).
    let lines_fresh = std::mem::take(&mut work.lines_fresh);
    let broken = internal_forces(model, state, work, pool, fracture, lines_fresh);
    if model.terms.pair_damping > 0.0 {
        crate::damping::add_damping(model, state, work, pool);
    }
    let contact = match &mut work.contact {
        Some(cl) => {
            use crate::contact::Broke;
            // The half-stencil kernels count what each slab broke.
            let slabs = model.mat.model == Law::Pmb && model.kernel != PmbKernel::Full;
            let broke = match broken {
                0 => Broke::No,
                _ if slabs => Broke::InSlabs(&work.slab_broken),
                _ => Broke::Somewhere,
            };
            crate::contact::contact_forces(model, state, cl, pool, broke)
        }
        None => false,
    };
    // A closing pass that ends an advance keeps the internal forces, where they are the
    // state's alone (u's: no pair damping) and no bond broke in the pass (whose forces are
    // then those of a pass at the same u, bit for bit), once external forces were set
    // (`Solid::set_external_forces` allocates the arrays: a standalone run never keeps).
    let keep = !work.no_int_reuse
        && work.f_int[0].len() == state.u[0].len()
        && model.terms.pair_damping == 0.0
        && broken == 0
        && kick.is_some()
        && open_next.is_none();
    finish_accelerations(
        model, state, work, ext, pool, kick, open_next, contact, keep,
    );
    work.int_fresh = keep;
    work.forces_stale = false;
    broken
}

/// The forces and accelerations at the current state where only the external force
/// densities changed since the internal ones were kept (`work.int_fresh`, see
/// `compute_forces`): the kept internal forces plus the other terms, the bits of
/// `compute_forces(.., false, None, None)` without its pass over the bonds (a coupled
/// advance's first forces, the fluid's new load in them). Returns false (nothing done) where
/// none are kept.
pub(crate) fn forces_from_kept(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
) -> bool {
    // (`no_int_reuse` keeps nothing: `int_fresh` is never set.)
    if !work.int_fresh {
        return false;
    }
    debug_assert!(!work.sums_in_uf, "a closing pass took the sums");
    const K: usize = PARTICLE_CHUNK;
    pool.install(|| {
        for (f, i) in work.force.iter_mut().zip(&work.f_int) {
            f.par_chunks_mut(K)
                .zip(i.par_chunks(K))
                .for_each(|(f, i)| f.copy_from_slice(i));
        }
    });
    finish_accelerations(model, state, work, ext, pool, None, None, false, false);
    work.forces_stale = false;
    work.int_reused += 1;
    true
}

/// Particles per task of the element-wise passes over the particles.
pub(crate) const PARTICLE_CHUNK: usize = 4096;

/// The force density's other terms and the accelerations, in one pass over the particles in
/// parallel (element-wise, so the same bits at any thread count): F += F_ext + b − c_g V, the
/// tractions, A = F / ρ (0 off the free particles), and with `kick` = Some(h) Verlet's closing
/// half kick V += h A. Where the compact kernel left its sums in `work.uf`, F starts from them
/// (zeroing them for the next pass); with `contact`, the contact forces are added to F first:
/// F = bonds (+ pair damping) + contact, as the separate passes summed it. With the kick in
/// this pass and `open_next` = Some(dt), the next sub-step's V += h A and U += dt V follow
/// each value's kick, and the compact kernel's lines take the new u (see `verlet`).
#[allow(clippy::too_many_arguments)]
fn finish_accelerations(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    kick: Option<f64>,
    open_next: Option<f64>,
    contact: bool,
    keep: bool,
) {
    const K: usize = PARTICLE_CHUNK;
    let t = state.time;
    let b = model.terms.body_force;
    let gd = model.terms.global_damping;
    let inv_rho = 1.0 / model.mat.rho;
    let all_free = model.ghosts.is_empty();
    let motion = &model.motion[..];
    // A = F / ρ on the free particles, 0 on the others.
    let accel = |f: f64, m: Motion| {
        if all_free || m == Motion::Free {
            f * inv_rho
        } else {
            0.0
        }
    };
    // The tractions come between the sum and the acceleration: with any, the kick waits.
    let fused_kick = if model.loads.is_empty() { kick } else { None };
    let open_next = fused_kick.and(open_next);
    // The three components in one pass over the particles (a task per chunk of particles;
    // three passes, one per component, took 1.2-1.25 times as long on the fibre block).
    let free = &model.free[..];
    // The sums' source: the compact kernel's lines, or the force arrays; then the contact
    // forces, if any, added in the same chunk.
    let sums = std::mem::take(&mut work.sums_in_uf);
    let n = state.u[0].len();
    let lines = (work.uf.len() == n).then_some(SendUf(work.uf.as_mut_ptr()));
    // The lines are written where the sums are taken from them or the next u goes in.
    let lines = lines.filter(|_| sums || open_next.is_some());
    let new_lines = open_next.is_some() && lines.is_some();
    // Between two sub-steps of one advance nothing reads F or A: with the sums in the lines,
    // they go from there through F and A in registers to V, U and the lines' u, and the force
    // and acceleration arrays are written by the advance's last sub-step only (the same
    // operations on each value as the general pass below).
    let between = sums && new_lines;
    let cf = work
        .contact
        .as_ref()
        .filter(|_| contact)
        .map(|cl| cl.forces());
    // Where the internal forces are kept: each chunk's sums, contact added, go there too.
    let kept = keep.then(|| SendF3(work.f_int.each_mut().map(|v| v.as_mut_ptr())));
    let [fx, fy, fz] = &mut work.force;
    let [ax, ay, az] = &mut state.a;
    let [vx, vy, vz] = &mut state.v;
    let [ux, uy, uz] = &mut state.u;
    let [ex, ey, ez] = ext;
    pool.install(|| {
        (
            fx.par_chunks_mut(K),
            fy.par_chunks_mut(K),
            fz.par_chunks_mut(K),
        )
            .into_par_iter()
            .zip((
                ax.par_chunks_mut(K),
                ay.par_chunks_mut(K),
                az.par_chunks_mut(K),
            ))
            .zip((
                vx.par_chunks_mut(K),
                vy.par_chunks_mut(K),
                vz.par_chunks_mut(K),
            ))
            .zip((ex.par_chunks(K), ey.par_chunks(K), ez.par_chunks(K)))
            .zip((
                ux.par_chunks_mut(K),
                uy.par_chunks_mut(K),
                uz.par_chunks_mut(K),
            ))
            .enumerate()
            .for_each(
                |(
                    j,
                    (((((fx, fy, fz), (ax, ay, az)), (vx, vy, vz)), (ex, ey, ez)), (ux, uy, uz)),
                )| {
                    let m = &free[j * K..][..fx.len()];
                    // SAFETY: chunk j's lines, which no other task touches.
                    let mut uf = lines.as_ref().map(|l| unsafe {
                        std::slice::from_raw_parts_mut(l.0.add(j * K), fx.len())
                    });
                    if let (true, Some(uf), Some(h), Some(dt)) =
                        (between, uf.as_deref_mut(), fused_kick, open_next)
                    {
                        let (u3, v3, e3) = ([ux, uy, uz], [vx, vy, vz], [ex, ey, ez]);
                        for (i, l) in uf.iter_mut().enumerate() {
                            let s = l.f.0;
                            l.f = crate::material::pmb_compact::P4::default();
                            let mut un = [0.0; 4];
                            for d in 0..3 {
                                let mut f = s[d];
                                if let Some(cf) = cf {
                                    f += cf[d][j * K + i];
                                }
                                f += e3[d][i] + b[d] - gd * v3[d][i];
                                let a = if m[i] { f * inv_rho } else { 0.0 };
                                let mut v = v3[d][i] + h * a;
                                v += h * a;
                                v3[d][i] = v;
                                u3[d][i] += dt * v;
                                un[d] = u3[d][i];
                            }
                            l.u = crate::material::pmb_compact::P4(un);
                        }
                        return;
                    }
                    if let Some(uf) = uf.as_deref_mut().filter(|_| sums) {
                        crate::material::pmb_compact::take_sums(uf, [fx, fy, fz]);
                    }
                    if let Some(cf) = cf {
                        for (f, c) in [&mut *fx, &mut *fy, &mut *fz].into_iter().zip(cf) {
                            for (f, c) in f.iter_mut().zip(&c[j * K..]) {
                                *f += c;
                            }
                        }
                    }
                    if let Some(kept) = kept.as_ref() {
                        for (f, &p) in [&*fx, &*fy, &*fz].into_iter().zip(&kept.0) {
                            // SAFETY: chunk j of an array of the particles, which no other
                            // task touches.
                            unsafe { std::slice::from_raw_parts_mut(p.add(j * K), f.len()) }
                                .copy_from_slice(f);
                        }
                    }
                    for (d, (f, a, v, e, u)) in [
                        (fx, ax, vx, ex, &mut *ux),
                        (fy, ay, vy, ey, &mut *uy),
                        (fz, az, vz, ez, &mut *uz),
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        let bd = b[d];
                        for i in 0..f.len() {
                            f[i] += e[i] + bd - gd * v[i];
                            a[i] = if m[i] { f[i] * inv_rho } else { 0.0 };
                            if let Some(h) = fused_kick {
                                v[i] += h * a[i];
                                if let Some(dt) = open_next {
                                    v[i] += h * a[i];
                                    u[i] += dt * v[i];
                                }
                            }
                        }
                    }
                    if let Some(uf) = uf.filter(|_| new_lines) {
                        crate::material::pmb_compact::put_u(uf, [ux, uy, uz]);
                    }
                },
            )
    });
    work.opened = open_next.is_some();
    work.lines_fresh = new_lines;
    if model.loads.is_empty() {
        return;
    }
    for &(c, tr, ramp) in &model.loads {
        let r = ramp_factor(t, ramp);
        for d in 0..3 {
            work.force[d][c] += tr[d] * r;
            state.a[d][c] = accel(work.force[d][c], motion[c]);
        }
    }
    if let Some(h) = kick {
        half_kick(state, pool, h);
    }
}

/// V += h A over the particles, in parallel (element-wise).
fn half_kick(state: &mut State, pool: &ThreadPool, h: f64) {
    const K: usize = PARTICLE_CHUNK;
    pool.install(|| {
        for d in 0..3 {
            let (v, a) = (&mut state.v[d], &state.a[d]);
            v.par_chunks_mut(K).zip(a.par_chunks(K)).for_each(|(v, a)| {
                for i in 0..v.len() {
                    v[i] += h * a[i];
                }
            });
        }
    });
}

/// Bond forces of the model into `work.force`; returns bonds broken. `lines_fresh`: the
/// compact kernel's lines hold u already.
pub(crate) fn internal_forces(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    pool: &ThreadPool,
    fracture: bool,
    lines_fresh: bool,
) -> u64 {
    let state_chunk = CHUNK * model.layout.n_off;
    let layout = &model.layout;
    let [fx, fy, fz] = &mut work.force;
    match model.mat.model {
        Law::Pmb if model.kernel == PmbKernel::Compact => {
            compact_pass(model, state, work, pool, fracture, lines_fresh)
        }
        Law::Pmb if model.kernel != PmbKernel::Full => {
            half_pass(model, state, work, pool, fracture)
        }
        Law::Pmb => {
            work.keff_stale = true;
            let inp = pmb::PmbInput {
                u: [&work.u_pad[0], &work.u_pad[1], &work.u_pad[2]],
                bonds: &model.bonds,
                fracture,
            };
            let intact = &mut state.intact;
            let stiff = &model.stiff;
            pool.install(|| {
                fx.par_chunks_mut(CHUNK)
                    .zip(fy.par_chunks_mut(CHUNK))
                    .zip(fz.par_chunks_mut(CHUNK))
                    .zip(intact.par_chunks_mut(state_chunk))
                    .zip(stiff.par_chunks(state_chunk))
                    .enumerate()
                    .map(|(ch, ((((fx, fy), fz), st), k))| {
                        pmb::chunk(&inp, layout.chunk_pieces(ch), k, st, [fx, fy, fz])
                    })
                    .sum::<u64>()
            })
        }
        Law::Lps => {
            let inp = lps::LpsInput {
                fracture,
                ..crate::view::lps_input(model, &work.u_pad, &[], &[])
            };
            let (intact, dev) = (&mut state.intact, &model.dev_factor);
            let (theta, q) = (&mut work.theta, &mut work.lps_q);
            let broken = pool.install(|| {
                theta
                    .par_chunks_mut(CHUNK)
                    .zip(q.par_chunks_mut(CHUNK))
                    .zip(intact.par_chunks_mut(state_chunk))
                    .zip(dev.par_chunks(state_chunk))
                    .enumerate()
                    .map(|(ch, (((th, q), st), g))| {
                        lps::dilatation_chunk(&inp, layout.chunk_pieces(ch), st, g, th, q)
                    })
                    .sum::<u64>()
            });
            pad_into(model, &work.theta, &mut work.theta_pad);
            pad_into(model, &work.lps_q, &mut work.lps_q_pad);
            let inp = lps::LpsInput {
                theta: &work.theta_pad,
                q: &work.lps_q_pad,
                ..inp
            };
            let (intact, dev) = (&state.intact, &model.dev_factor);
            pool.install(|| {
                fx.par_chunks_mut(CHUNK)
                    .zip(fy.par_chunks_mut(CHUNK))
                    .zip(fz.par_chunks_mut(CHUNK))
                    .zip(intact.par_chunks(state_chunk))
                    .zip(dev.par_chunks(state_chunk))
                    .enumerate()
                    .for_each(|(ch, ((((fx, fy), fz), st), g))| {
                        lps::force_chunk(&inp, layout.chunk_pieces(ch), st, g, [fx, fy, fz])
                    })
            });
            broken
        }
    }
}

/// The half-stencil PMB pass: even slabs, then odd slabs, then the padded sums into
/// `work.force`; after breaks, the mirror pass. Returns directed bonds broken.
/// Rebuilds `keff` from `stiff` and `intact` when they changed outside the PMB kernels.
fn refresh_keff(model: &Model, state: &State, work: &mut Work, pool: &ThreadPool) {
    if work.keff_stale {
        let (keff, stiff, intact) = (&mut work.keff, &model.stiff, &state.intact);
        pool.install(|| {
            keff.par_chunks_mut(CHUNK)
                .zip(stiff.par_chunks(CHUNK))
                .zip(intact.par_chunks(CHUNK))
                .for_each(|((k, s), st)| {
                    for i in 0..k.len() {
                        k[i] = if st[i] & 1 == 1 { s[i] } else { 0.0 };
                    }
                })
        });
        work.keff_stale = false;
        work.kb_stale = true;
    }
}

/// The compact kernel's pass (see `pmb_compact`); forces straight into `work.force`.
fn compact_pass(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    pool: &ThreadPool,
    fracture: bool,
    lines_fresh: bool,
) -> u64 {
    use crate::material::pmb_compact::{self, UF};
    const K: usize = PARTICLE_CHUNK;
    refresh_keff(model, state, work, pool);
    if work.compact.is_none() {
        work.compact = Some(pmb_compact::CompactPlan::new(
            &model.lat,
            &model.bonds,
            &model.layout,
            &model.occ,
        ));
        work.kb_stale = true;
        work.uf = vec![UF::default(); state.u[0].len()];
    }
    let plan = work.compact.as_mut().expect("built above");
    if work.kb_stale {
        plan.refresh_kb(&work.keff);
        work.kb_stale = false;
    }
    // Unless the Verlet pass that moved the particles wrote them (see `verlet`).
    if !lines_fresh {
        let [ux, uy, uz] = &state.u;
        pool.install(|| {
            work.uf.par_chunks_mut(K).enumerate().for_each(|(j, uf)| {
                pmb_compact::put_u(uf, [&ux[j * K..], &uy[j * K..], &uz[j * K..]])
            })
        });
    }
    let sh = pmb_compact::Shared {
        uf: work.uf.as_mut_ptr(),
        st: state.intact.as_mut_ptr(),
        keff: work.keff.as_mut_ptr(),
        recs: plan.recs.as_mut_ptr(),
        consts: plan.consts.as_ptr(),
        sidx: plan.sidx.as_ptr(),
    };
    let plan = &*plan;
    let portable = work.portable;
    by_colour(pool, &mut work.slab_broken, |s, _| {
        // SAFETY: slabs of one colour touch disjoint particles and bonds (slab s writes only
        // slabs s and s + 1); the arrays outlive the pass.
        unsafe { pmb_compact::slab(plan, sh, s, fracture, portable) }
    });
    // Without pair damping the closing pass takes the sums from here (and zeroes them);
    // with it, the sums go out into the force arrays first, for the damping to add to.
    work.sums_in_uf = model.terms.pair_damping <= 0.0;
    let broken: u64 = work.slab_broken.iter().sum();
    if broken > 0 {
        mirror_broken(model, state, work, pool);
    }
    if work.sums_in_uf {
        return 2 * broken;
    }
    // The sums out into the force arrays, and back to zero for the next pass.
    let [fx, fy, fz] = &mut work.force;
    pool.install(|| {
        work.uf
            .par_chunks_mut(K)
            .zip(fx.par_chunks_mut(K))
            .zip(fy.par_chunks_mut(K))
            .zip(fz.par_chunks_mut(K))
            .for_each(|(((uf, x), y), z)| pmb_compact::take_sums(uf, [x, y, z]))
    });
    2 * broken
}

/// After a pass that broke bonds: copies each pair's state to the lower-half entry of its
/// upper end, in the slabs that broke bonds and the ones after them (see
/// `pmb_half::mirror`), so the full state stays symmetric.
fn mirror_broken(model: &Model, state: &mut State, work: &Work, pool: &ThreadPool) {
    let half = work.half.as_ref().expect("PMB solids have a plan");
    let (occ, layout, counts) = (&model.occ, &model.layout, &work.slab_broken);
    let st = SendState(state.intact.as_mut_ptr());
    pool.install(|| {
        (0..counts.len())
            .into_par_iter()
            .filter(|&s| counts[s] > 0 || (s > 0 && counts[s - 1] > 0))
            .for_each(|s| {
                #[allow(clippy::redundant_locals)]
                let st = st;
                // SAFETY: the mirror writes only slab s's lower-half entries and reads
                // upper-half entries, which no task writes now.
                unsafe { pmb_half::mirror(half, occ, layout, st.0, s) }
            })
    });
}

fn half_pass(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    pool: &ThreadPool,
    fracture: bool,
) -> u64 {
    refresh_keff(model, state, work, pool);
    if work.f_pad[0].is_empty() {
        // On the kernel's first pass (see `sync_padded`).
        let npad = pmb::padded_len(&model.lat);
        work.f_pad = std::array::from_fn(|_| vec![0.0; npad]);
    }
    let plan = work.half.as_ref().expect("PMB solids have a plan");
    let inp = pmb_half::HalfInput {
        u: [&work.u_pad[0], &work.u_pad[1], &work.u_pad[2]],
        plan,
        fracture,
    };
    let [a, b, c] = &mut work.f_pad;
    let sh = pmb_half::Shared {
        f: [a.as_mut_ptr(), b.as_mut_ptr(), c.as_mut_ptr()],
        st: state.intact.as_mut_ptr(),
        keff: work.keff.as_mut_ptr(),
    };
    by_colour(pool, &mut work.slab_broken, |s, first| {
        // SAFETY: slabs of one colour touch disjoint particles (slab s writes only slabs s
        // and s + 1); the arrays outlive the pass.
        unsafe { pmb_half::slab(&inp, sh, s, first) }
    });
    let broken: u64 = work.slab_broken.iter().sum();
    if broken > 0 {
        mirror_broken(model, state, work, pool);
    }
    for d in 0..3 {
        let (f, fp) = (&mut work.force[d], &work.f_pad[d]);
        for sg in &model.lat.segments {
            copy_run(&mut f[sg.start..][..sg.len], &fp[sg.pad_start..][..sg.len]);
        }
    }
    2 * broken
}

/// Copies a run of a particle array: fixed-size moves for the short runs of a porous body (a
/// `memcpy` call per run of three costs more than the copy), `copy_from_slice` for long ones.
#[inline]
fn copy_run(dst: &mut [f64], src: &[f64]) {
    let n = dst.len();
    assert_eq!(n, src.len());
    // Fixed-size copies of the run's ends, overlapping where the run is shorter than their sum
    // (a loop here becomes a `memcpy` call again: the compiler recognises it).
    match n {
        0 => {}
        1..4 => {
            dst[0] = src[0];
            dst[n / 2] = src[n / 2];
            dst[n - 1] = src[n - 1];
        }
        4..8 => {
            dst[..4].copy_from_slice(&src[..4]);
            dst[n - 4..].copy_from_slice(&src[n - 4..]);
        }
        8..16 => {
            dst[..8].copy_from_slice(&src[..8]);
            dst[n - 8..].copy_from_slice(&src[n - 8..]);
        }
        _ => dst.copy_from_slice(src),
    }
}

/// Runs `slab(s, first_colour)` for every z-slab of the PMB kernels into `counts[s]`: the even
/// slabs in parallel, then the odd ones, so that every particle receives its contributions in
/// a fixed sequence whatever the thread count.
fn by_colour(
    pool: &rayon::ThreadPool,
    counts: &mut [u64],
    slab: impl Fn(usize, bool) -> u64 + Sync,
) {
    pool.install(|| {
        for colour in 0..2 {
            counts
                .par_iter_mut()
                .enumerate()
                .filter(|(s, _)| s % 2 == colour)
                .for_each(|(s, nb)| *nb = slab(s, colour == 0));
        }
    });
}

/// The bond state pointer, for the mirror pass of the compact kernel.
#[derive(Clone, Copy)]
struct SendState(*mut u8);

/// The compact kernel's lines, for the closing pass's chunks.
pub(crate) struct SendUf(pub(crate) *mut crate::material::pmb_compact::UF);
// SAFETY: the closing pass's tasks touch disjoint chunks.
unsafe impl Send for SendUf {}
unsafe impl Sync for SendUf {}
/// The kept internal forces' three arrays, for the closing pass's chunks.
struct SendF3([*mut f64; 3]);
// SAFETY: the closing pass's tasks touch disjoint chunks.
unsafe impl Send for SendF3 {}
unsafe impl Sync for SendF3 {}
// SAFETY: the mirror tasks write disjoint entries (see `pmb_half::mirror`).
unsafe impl Send for SendState {}
unsafe impl Sync for SendState {}
