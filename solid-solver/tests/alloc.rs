//! A time step allocates nothing: all scratch is built at set-up (STYLE §1).

use solid_solver::Solid;
use solid_solver::schema::SolidCase;

#[global_allocator]
static A: coupler_proto::alloc_count::Counting = coupler_proto::alloc_count::Counting;

#[test]
fn advance_allocates_nothing() {
    use coupler_proto::alloc_count::{threads, wait_for_threads};
    let base = threads();
    for (model, integrator, compact) in [
        ("pmb", "verlet", false),
        ("pmb", "verlet", true),
        ("lps", "rk3", false),
    ] {
        let nu = if model == "lps" { 0.3 } else { 0.25 };
        let text = format!(
            "version = 1\n[solid]\nspacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [9.0, 6.0, 5.0]\n[solid.material]\nmodel = \"{model}\"\nE = 1.0\nnu = {nu}\nrho = 1.0\ns0 = 0.001\n[solid.damping]\npair = 0.1\n[solid.contact]\nenabled = true\n[solid.time]\nintegrator = \"{integrator}\"\n[solid.loads]\ninitial_velocity = [0.0, 0.0, 0.01]\n"
        );
        // The last solid's pool gone, its workers' teardown with it.
        assert!(
            wait_for_threads(base),
            "the last pool's threads did not end"
        );
        let case = SolidCase::from_toml_str(&text, "alloc.toml".as_ref()).unwrap();
        let mut s = Solid::new(case.solid.as_ref().unwrap()).unwrap();
        if compact {
            s.set_pmb_kernel(solid_solver::PmbKernel::Compact);
        }
        for c in 0..s.len() {
            let x = s.reference_position(c);
            s.set_state(c, [0.0; 3], [0.02 * (x[0] - 4.5).signum(), 0.0, 0.0]);
        }
        let dt = s.stable_dt();
        // Warm-up: rayon's pool starts its threads and sets up its sleep state lazily.
        for _ in 0..5 {
            s.advance(2.5 * dt).unwrap();
        }
        let before = coupler_proto::alloc_count::allocations();
        for _ in 0..20 {
            s.advance(2.5 * dt).unwrap();
        }
        let n = coupler_proto::alloc_count::allocations() - before;
        assert!(s.broken_total() > 0, "{model}: the test should break bonds");
        // rayon's injector (crossbeam) allocates one block per 63 entries into the pool from
        // outside; `advance` enters it once, so 20 advances may see at most one such block.
        assert!(
            n <= 1,
            "{model}/{integrator} (compact: {compact}): {n} allocations in 20 advances"
        );
    }
}
