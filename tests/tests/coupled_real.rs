//! Coupled runs of the real solvers on the tiny case `configs/tests/coupled-tiny.toml`:
//! through the launcher and two processes, and in one process (the libraries called directly
//! over `coupling::InProcess`), which must give the same bytes.

use coupler_proto::transport::{RunId, run_files};
use e2e_tests::Case;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A case directory holding `configs/tests/<name>.toml` with the programs of this build and
/// `edits` (pairs of exact text to replace) applied.
fn case_dir(name: &str, tag: &str, edits: &[(&str, &str)]) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/tests")
        .join(format!("{name}.toml"));
    let mut text = std::fs::read_to_string(&src).unwrap();
    text = text.replace(
        "solid_program = \"solid-solver\"",
        &format!(
            "solid_program = {:?}\nfluid_program = {:?}",
            env!("CARGO_BIN_EXE_coupled-solid"),
            env!("CARGO_BIN_EXE_coupled-fluid")
        ),
    );
    for (a, b) in edits {
        assert!(text.contains(a), "{a:?} not in {}", src.display());
        text = text.replace(a, b);
    }
    let dir = std::env::temp_dir().join(format!(
        "fsi-real-{tag}-{}-{}",
        std::process::id(),
        RunId::new_unique()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("case.toml"), text).unwrap();
    dir
}

fn launch(sub: &str, dir: &Path) -> (Output, String, String) {
    let mut cmd = Command::new(e2e_tests::launcher());
    cmd.arg(sub).arg(dir);
    if sub == "start" {
        cmd.arg("--no-progress");
    }
    let o = cmd.output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    (o, out, err)
}

fn run_id(stdout: &str) -> RunId {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("launcher: run "))
        .unwrap();
    RunId::parse(&line["launcher: run ".len()..][..16]).unwrap()
}

fn pvd_times(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| l.split("timestep=\"").nth(1))
        .map(|r| r.split('"').next().unwrap().to_string())
        .collect()
}

/// The coupled run in one process: the same participants as the two programs, driven by the
/// same plan (`coupler_proto::participant::run_in_process`), writing the same files into
/// `dir/output`; restored from the checkpoint folder `from` when given.
fn run_in_process(dir: &Path, from: Option<&Path>) {
    let case = Case::load(dir).unwrap();
    let out = dir.join(&case.run.output_dir);
    let mut fluid = fluid_solver::coupled::CoupledFluid::new(&case.solid_unread(), &out).unwrap();
    let facts = fluid_solver::schema::fluid_facts(case.fluid.as_ref().unwrap());
    let mut solid =
        solid_solver::coupled::CoupledSolid::new(&case.fluid_unread(), dir, &out, &facts).unwrap();
    let plan = coupler_proto::plan::Plan::of(&case).unwrap();
    coupler_proto::participant::run_in_process(&plan, &mut solid, &mut fluid, &out, from).unwrap();
}

#[test]
fn tiny_real_case_runs_to_completion_with_outputs_at_the_same_times() {
    let dir = case_dir("coupled-tiny", "e2e", &[]);
    let (o, out, err) = launch("start", &dir);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("run finished: 12 steps"), "{out}");
    let o_dir = dir.join("output");
    for k in [0, 4, 8, 12] {
        for f in [format!("fluid_{k:08}.vti"), format!("solid_{k:08}.vtp")] {
            let bytes = std::fs::read(o_dir.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert!(bytes.starts_with(b"<?xml"), "{f}");
            let tail = String::from_utf8_lossy(&bytes[bytes.len() - 40..]).into_owned();
            assert!(tail.contains("</VTKFile>"), "{f} is complete: {tail:?}");
        }
    }
    let (tf, ts) = (
        pvd_times(&o_dir.join("fluid.pvd")),
        pvd_times(&o_dir.join("solid.pvd")),
    );
    assert_eq!(tf.len(), 4);
    let (tf, ts): (Vec<f64>, Vec<f64>) = (
        tf.iter().map(|t| t.parse().unwrap()).collect(),
        ts.iter().map(|t| t.parse().unwrap()).collect(),
    );
    for (a, b) in tf.iter().zip(&ts) {
        assert!(
            (a - b).abs() <= 1e-12 * a.abs().max(1.0),
            "{tf:?} vs {ts:?}"
        );
    }
    // The solid saw every step in order.
    let csv = std::fs::read_to_string(o_dir.join("broken_bonds.csv")).unwrap();
    let steps: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(steps, (1..=12).collect::<Vec<_>>());
    // Held fixed for N_fix = 4 steps (R = 0), then sub-stepped.
    let subs: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert!(
        subs[..4].iter().all(|&r| r == 0) && subs[4..].iter().all(|&r| r >= 1),
        "{subs:?}"
    );
    // The solver logs are plain text (no colour escapes when not a terminal).
    for log in ["fluid.log", "solid.log"] {
        let text = std::fs::read_to_string(o_dir.join(log)).unwrap();
        assert!(!text.contains('\u{1b}'), "{log}: {text:?}");
    }
    let solid_log = std::fs::read_to_string(o_dir.join("solid.log")).unwrap();
    assert!(solid_log.contains("fracture switched"), "{solid_log}");
    // The critical stretch the run breaks bonds with, and where it came from (SPEC §4).
    assert!(
        solid_log.contains("critical stretch") && solid_log.contains("s0=0.01 from=\"s0\""),
        "{solid_log}"
    );
    assert!(run_files(run_id(&out)).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The columns of a CSV file by header name (every value as f64).
fn csv_columns(path: &Path) -> std::collections::BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: std::collections::BTreeMap<String, Vec<f64>> =
        head.iter().map(|h| (h.clone(), Vec::new())).collect();
    for l in lines {
        for (h, v) in head.iter().zip(l.split(',')) {
            cols.get_mut(h).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

/// The summary's per-step figures are medians of what coupling-steps.csv holds, each labelled
/// (the medians of the parts do not add up to the median of the whole step, and the summary
/// does not pretend they do); every row's parts add up to its wall time; coupling-steps.csv,
/// broken_bonds.csv and the VTK file names count steps alike (step k = after k steps, at the
/// same time), with one 8-digit padding for both solvers.
#[test]
fn the_summary_the_csvs_and_the_file_names_count_steps_alike() {
    let dir = case_dir("coupled-tiny", "steps", &[]);
    let (o, out, err) = launch("start", &dir);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let o_dir = dir.join("output");
    let steps = csv_columns(&o_dir.join("coupling-steps.csv"));
    let solid = csv_columns(&o_dir.join("broken_bonds.csv"));
    let want: Vec<f64> = (1..=12).map(|k| k as f64).collect();
    assert_eq!(steps["step"], want);
    assert_eq!(solid["step"], want);
    for (a, b) in steps["time"].iter().zip(&solid["time"]) {
        assert!(
            (a - b).abs() <= 1e-12 * a.abs(),
            "{:?} vs {:?}",
            steps["time"],
            solid["time"]
        );
    }
    for name in ["fluid", "solid"] {
        let times = pvd_times(&o_dir.join(format!("{name}.pvd")));
        let text = std::fs::read_to_string(o_dir.join(format!("{name}.pvd"))).unwrap();
        for (i, k) in [4usize, 8, 12].iter().enumerate() {
            let ext = if name == "fluid" { "vti" } else { "vtp" };
            assert!(text.contains(&format!("{name}_{k:08}.{ext}")), "{text}");
            let t: f64 = times[i + 1].parse().unwrap();
            let t_csv = steps["time"][k - 1];
            assert!(
                (t - t_csv).abs() <= 1e-9 * t_csv,
                "{name} file {k}: {t} vs {t_csv}"
            );
        }
    }
    let (wall, fluid, solid_s, exch) = (
        &steps["wall_s"],
        &steps["fluid_s"],
        &steps["solid_s"],
        &steps["exchange_s"],
    );
    // The exchange is what the solvers' own compute times leave of the step's wall time; it
    // is 0 (never negative) where the two overlap (the solid's marker work runs while the
    // fluid starts its step).
    for i in 0..wall.len() {
        let sum = fluid[i] + solid_s[i] + exch[i];
        let ok = if exch[i] > 0.0 {
            (sum - wall[i]).abs() <= 1e-6 * wall[i]
        } else {
            exch[i] == 0.0 && sum >= wall[i] * (1.0 - 1e-6)
        };
        assert!(
            ok,
            "row {i}: {} + {} + {} vs {}",
            fluid[i], solid_s[i], exch[i], wall[i]
        );
    }
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    let line = out
        .lines()
        .find(|l| l.contains("per step: median wall "))
        .unwrap_or_else(|| panic!("no per-step line: {out}"));
    let ms = |label: &str| -> f64 {
        let rest = line
            .split(label)
            .nth(1)
            .unwrap_or_else(|| panic!("{label:?}: {line}"));
        rest.trim_start()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(line.contains("; medians of the parts: "), "{line}");
    for (label, col) in [
        ("median wall", wall),
        ("fluid", fluid),
        ("solid", solid_s),
        ("exchange", exch),
    ] {
        let printed = ms(label);
        let m = 1e3 * median(col);
        assert!(
            (printed - m).abs() <= 5.1e-4,
            "{label}: printed {printed}, csv {m}: {line}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The last step's load the solid received and the fluid's forcing integral, from a run's
/// `coupling-steps.csv` in `out`.
fn last_loads(out: &Path) -> ([f64; 3], [f64; 3]) {
    let csv = std::fs::read_to_string(out.join("coupling-steps.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let pick = |names: [&str; 3]| std::array::from_fn(|d| last[col(names[d])]);
    (
        pick(["load_x", "load_y", "load_z"]),
        pick(["forcing_x", "forcing_y", "forcing_z"]),
    )
}

/// The dt column of coupling-steps.csv.
fn step_dts(out: &Path) -> Vec<f64> {
    std::fs::read_to_string(out.join("coupling-steps.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect()
}

/// A CFL per phase (`coupling.cfl`, SPEC §4's 1.0 then 0.9): the tiny case (fixed for steps
/// 0-3) with `[0.5, 0.25]` takes the dt of `fluid.time.cfl = 0.5` while the solid is fixed and
/// half of it from step 4 on (the flow changes by well under 1 % in a step), and a fixed
/// `fluid.time.dt` with a CFL per phase is refused.
#[test]
fn a_cfl_per_phase_halves_the_dt_when_the_solid_is_freed() {
    let base = case_dir("coupled-tiny", "cfl-base", &[]);
    assert!(launch("start", &base).0.status.success());
    let per = case_dir(
        "coupled-tiny",
        "cfl-phase",
        &[("fixed_steps = 4", "fixed_steps = 4\ncfl = [0.5, 0.25]")],
    );
    let (o, out, err) = launch("start", &per);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let (a, b) = (
        step_dts(&base.join("output")),
        step_dts(&per.join("output")),
    );
    for n in 0..4 {
        assert!(
            (b[n] / a[n] - 1.0).abs() < 1e-9,
            "fixed step {n}: {} vs {}",
            b[n],
            a[n]
        );
    }
    let ratio = b[4] / b[3];
    assert!((ratio - 0.5).abs() < 0.005, "dt(4) / dt(3) = {ratio}");
    assert!(b[5..].iter().all(|&dt| dt < 0.6 * a[3]), "{b:?}");
    let bad = case_dir(
        "coupled-tiny",
        "cfl-bad",
        &[
            ("fixed_steps = 4", "fixed_steps = 4\ncfl = [1.0, 1.5]"),
            ("cfl = 0.5", "dt = 0.01"),
        ],
    );
    let (o, _, err) = launch("check", &bad);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("coupling.cfl = [1.0, 1.5]: expected two CFL numbers in (0, 1]")
            && err.contains("absent while fluid.time.dt = 0.01 fixes the step"),
        "{err}"
    );
    for d in [base, per, bad] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// The load the solid receives in a real two-process run: the tiny case with the block held
/// fixed for 40 steps (the channel flow develops around it). At the last step the summed force
/// the solid applied (`coupling-steps.csv`, load_*) points downstream and lifts the block, and
/// equals the fluid's own forcing integral on the markers (forcing_*), each component within
/// 5 % (issue 9's goal; the default forcing rule makes them equal to the printed digits, where
/// the probe rule gave 0.634 of the drag on this block 6 cells long and 3 high).
#[test]
fn the_load_on_a_fixed_block_matches_the_fluids_forcing() {
    let dir = case_dir(
        "coupled-tiny",
        "load",
        &[
            ("fixed_steps = 4", "fixed_steps = 40"),
            ("fracture_from = 8", "fracture_from = 40"),
            ("steps = 12", "steps = 40"),
            ("output_every = 4", "output_every = 40"),
        ],
    );
    let (o, out, err) = launch("start", &dir);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("load on the solid, last step:"), "{out}");
    // The tiny case gives s0 = 0.01 and breaks bonds from step 40 (issue 11: s0 and its source
    // in the summary).
    assert!(
        out.contains("critical stretch s0 = ") && out.contains("(given); bonds break from step 40"),
        "{out}"
    );
    let (load, forcing) = last_loads(&dir.join("output"));
    println!("last step: load {load:?}, forcing integral {forcing:?}");
    assert!(
        load[0] > 0.0,
        "the flow pushes the block downstream: {load:?}"
    );
    assert!(load[2] > 0.0, "the flow lifts the block: {load:?}");
    for (d, name) in [(0, "drag"), (2, "lift")] {
        assert!(
            (load[d] - forcing[d]).abs() < 0.05 * forcing[d].abs(),
            "{name}: received {} vs forcing integral {}",
            load[d],
            forcing[d]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Non-default load rule, probe rules and retraction: the in-process driver must reach the
/// same IBM.
const PROBE_RULES: (&str, &str) = (
    "probe_length = 2.0",
    "probe_length = 2.0\nretraction = 0.5\nload = \"probes\"\nprobe_gradient = \"one_sided\"\nprobe_pressure = \"extrapolated\"",
);

#[test]
fn in_process_and_two_process_runs_give_the_same_bytes() {
    let two = case_dir("coupled-tiny", "two", &[PROBE_RULES]);
    let (o, out, err) = launch("start", &two);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let one = case_dir("coupled-tiny", "one", &[PROBE_RULES]);
    run_in_process(&one, None);
    for f in [
        "fluid_00000004.vti",
        "fluid_00000012.vti",
        "solid_00000008.vtp",
        "solid_00000012.vtp",
    ] {
        let a = std::fs::read(two.join("output").join(f)).unwrap();
        let b = std::fs::read(one.join("output").join(f)).unwrap();
        assert!(
            a == b,
            "{f}: the two-process run differs from the in-process run"
        );
    }
    // The solid really moved (otherwise equality would say little).
    let a = std::fs::read(two.join("output/solid_00000000.vtp")).unwrap();
    let b = std::fs::read(two.join("output/solid_00000012.vtp")).unwrap();
    assert!(a != b);
    let _ = std::fs::remove_dir_all(&two);
    let _ = std::fs::remove_dir_all(&one);
}

/// The tiny case with bonds breaking from step 8 on (s0 lowered, fracture from step 4) and
/// contact on, `steps` long, with a checkpoint every 6 steps.
fn breaking_case(tag: &str, steps: u64) -> PathBuf {
    case_dir(
        "coupled-tiny",
        tag,
        &[
            ("s0 = 0.01", "s0 = 0.0002"),
            ("fracture_from = 8", "fracture_from = 4"),
            ("steps = 12", &format!("steps = {steps}")),
            ("output_every = 4", "output_every = 4\ncheckpoint_every = 6"),
            (
                "[coupling]",
                "[solid.contact]\nenabled = true\n\n[coupling]",
            ),
        ],
    )
}

/// What a resumed run must reproduce: every VTK file and collection and broken_bonds.csv,
/// byte for byte, and coupling-steps.csv without its timing columns (wall_s, fluid_s,
/// solid_s, exchange_s).
fn run_outputs(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut m = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(dir.join("output")).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let keep = [".vti", ".vtp", ".pvd"].iter().any(|x| name.ends_with(x))
            || name == "broken_bonds.csv";
        if keep {
            m.insert(name, std::fs::read(e.path()).unwrap());
        } else if name == "coupling-steps.csv" {
            let text = std::fs::read_to_string(e.path()).unwrap();
            let rows: String = text
                .lines()
                .map(|l| {
                    let f: Vec<&str> = l.split(',').collect();
                    format!("{},{}\n", f[..3].join(","), f[7..].join(","))
                })
                .collect();
            m.insert(name, rows.into_bytes());
        }
    }
    m
}

fn set_steps(dir: &Path, from: u64, to: u64) {
    let f = dir.join("case.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    let a = format!("steps = {from}\n");
    assert!(text.contains(&a));
    std::fs::write(&f, text.replace(&a, &format!("steps = {to}\n"))).unwrap();
}

fn assert_same_outputs(a: &Path, b: &Path) {
    let (x, y) = (run_outputs(a), run_outputs(b));
    assert_eq!(
        x.keys().collect::<Vec<_>>(),
        y.keys().collect::<Vec<_>>(),
        "the same files"
    );
    assert!(
        x.len() >= 17,
        "VTK files, collections and CSVs: {:?}",
        x.keys()
    );
    for (name, bytes) in &x {
        assert!(
            *bytes == y[name],
            "{name}: the resumed run differs from the run that never stopped"
        );
    }
}

/// Resume is bitwise: 24 steps in one go equal 12 steps, stop, raise run.steps to 24,
/// `launcher resume`, 12 more: the same bytes in every VTK file and collection and in
/// broken_bonds.csv, the same rows in coupling-steps.csv (timings aside), with fracture and
/// contact on and bonds breaking in both halves.
#[test]
fn a_resumed_run_gives_the_same_bytes_as_one_that_never_stopped() {
    let whole = breaking_case("whole", 24);
    let (o, out, err) = launch("start", &whole);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let halves = breaking_case("halves", 12);
    let (o, out, err) = launch("start", &halves);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    set_steps(&halves, 12, 24);
    // A copy of the checkpoint of step 12 for the in-process resume below (the resumed run
    // keeps only the newest two).
    let ck = halves.join("saved-step-12");
    std::fs::create_dir_all(&ck).unwrap();
    let c12 = halves.join("output/checkpoints/step_00000012");
    for e in std::fs::read_dir(&c12).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), ck.join(e.file_name())).unwrap();
    }
    let (o, out, err) = launch("resume", &halves);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("resumed at step 12 of 24"), "{out}");
    let broken: Vec<u64> = std::fs::read_to_string(whole.join("output/broken_bonds.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert!(
        broken[11] > 0 && broken[23] > broken[11],
        "bonds break in both halves: {broken:?}"
    );
    // No two particles come closer than r_c / 2 = Δs / 2 (Δs = 1/32), bonded or not, at any
    // output (issue 11 asks it of a coupled fracture run). In these 24 steps the pieces do not
    // yet approach each other: the closest pair stays 0.998 Δs apart with contact off too, so
    // this guards the run, it does not exercise the contact force (the solid's own contact
    // tests do).
    for k in (0..=24).step_by(4) {
        let f = whole.join(format!("output/solid_{k:08}.vtp"));
        let x = coupler_proto::files::read_vtk_array(&f, "Points").unwrap();
        let n = x.len();
        let closest = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| {
                let (a, b) = (x.get::<3>(i), x.get::<3>(j));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest > 0.5 / 32.0,
            "step {k}: two particles {closest} apart"
        );
    }
    assert_same_outputs(&whole, &halves);
    // The in-process driver resumes from the same checkpoint to the same bytes too.
    let inproc = breaking_case("inproc", 24);
    run_in_process(&inproc, None);
    assert_same_vtk(&whole, &inproc);
    let again = breaking_case("again", 24);
    std::fs::create_dir_all(again.join("output")).unwrap();
    run_in_process(&again, Some(&ck));
    for f in [
        "fluid_00000024.vti",
        "solid_00000024.vtp",
        "broken_bonds.csv",
    ] {
        assert!(
            std::fs::read(whole.join("output").join(f)).unwrap()
                == std::fs::read(again.join("output").join(f)).unwrap(),
            "{f}: in-process resume differs"
        );
    }
    for d in [whole, halves, inproc, again] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

fn assert_same_vtk(a: &Path, b: &Path) {
    for (name, bytes) in run_outputs(a) {
        if name.ends_with(".vti") || name.ends_with(".vtp") {
            let other = std::fs::read(b.join("output").join(&name)).unwrap();
            assert!(bytes == other, "{name} differs");
        }
    }
}

/// A checkpoint that is corrupt, of another case or of another format is refused with a
/// message naming the file and the reason; with an older complete one there, that one is
/// used and the bad one named.
#[test]
fn bad_checkpoints_are_refused_by_name_and_an_older_one_is_used() {
    let dir = breaking_case("badck", 12);
    let (o, out, err) = launch("start", &dir);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    set_steps(&dir, 12, 14);
    let root = dir.join("output/checkpoints");
    let (c6, c12) = (root.join("step_00000006"), root.join("step_00000012"));
    assert!(c6.join("MANIFEST.toml").exists() && c12.join("MANIFEST.toml").exists());
    // 1. Corrupt: one byte of the newest solid file flipped.
    let f = c12.join("solid.ckpt");
    let mut bytes = std::fs::read(&f).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x40;
    std::fs::write(&f, &bytes).unwrap();
    let (o, out, err) = launch("resume", &dir);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        err.contains("passing over the checkpoint")
            && err.contains("solid.ckpt")
            && err.contains("does not match the manifest"),
        "{err}"
    );
    assert!(out.contains("resumed at step 6 of 14"), "{out}");
    // 2. Another format version: refused, naming the manifest.
    let dir2 = breaking_case("format", 12);
    assert!(launch("start", &dir2).0.status.success());
    let current = coupler_proto::checkpoint::FORMAT_VERSION;
    set_manifest_format(&dir2, current, 0);
    let (o, _, err) = launch("resume", &dir2);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("MANIFEST.toml: checkpoint format version 0")
            && err.contains("nothing to resume"),
        "{err}"
    );
    // 3. Another case (the solid's E changed): refused.
    set_manifest_format(&dir2, 0, current);
    let f = dir2.join("case.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    std::fs::write(&f, text.replace("E = 2000.0", "E = 2100.0")).unwrap();
    let (o, _, err) = launch("resume", &dir2);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("another case"), "{err}");
    // 4. A finished run cannot be resumed without raising run.steps.
    let dir3 = breaking_case("finished", 12);
    assert!(launch("start", &dir3).0.status.success());
    let (o, _, err) = launch("resume", &dir3);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("raise run.steps"), "{err}");
    for d in [dir, dir2, dir3] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// Rewrites the format version in every checkpoint manifest of the case in `dir`.
fn set_manifest_format(dir: &Path, from: u32, to: u32) {
    for c in checkpoint_dirs(dir) {
        let m = c.join("MANIFEST.toml");
        let text = std::fs::read_to_string(&m).unwrap();
        let (a, b) = (format!("format = {from}\n"), format!("format = {to}\n"));
        assert!(text.contains(&a), "{}", m.display());
        std::fs::write(&m, text.replace(&a, &b)).unwrap();
    }
}

fn checkpoint_dirs(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir.join("output/checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect()
}

#[test]
fn a_solid_outside_the_fluid_box_and_a_dt_it_cannot_sub_step_are_refused() {
    let dir = case_dir(
        "coupled-tiny",
        "refuse",
        &[
            ("max = [0.5, 0.35, 0.1]", "max = [0.5, 0.6, 0.1]"),
            ("fracture_from = 8", "fracture_from = 8\nmax_substeps = 2"),
        ],
    );
    for sub in ["check", "start"] {
        let (o, out, err) = launch(sub, &dir);
        assert_eq!(o.status.code(), Some(2), "{sub}: {out}{err}");
        assert!(err.contains("2 problem(s)"), "{err}");
        assert!(
            err.contains("solid = \"particles spanning [0.3, 0.15, 0.0]..[0.5, 0.6, 0.1]\": expected a solid inside the fluid box [0.0, 0.0, 0.0]..[1.0, 0.5, 0.5]"),
            "{err}"
        );
        assert!(
            err.contains("a step the solid can sub-step")
                && err.contains("exceeds coupling.max_substeps = 2"),
            "{err}"
        );
        assert!(!dir.join("output").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The added-mass study of the issue: the tiny case with a stiff solid (E = 2e4) free from step
/// 2, for rho_s/rho_f = 800, 10, 2, 1 (rho_f = 1). Each run either stays stable or stops with a
/// message naming the added-mass instability. Prints one line per ratio.
/// `cargo test --release -p e2e-tests --test coupled_real -- --ignored --nocapture stability`
#[test]
#[ignore]
fn stability_study_density_ratios() {
    let mut lines = Vec::new();
    for rho in ["800.0", "10.0", "2.0", "1.0"] {
        let dir = case_dir(
            "coupled-tiny",
            &format!("rho{rho}"),
            &[
                ("rho = 800.0", &format!("rho = {rho}")),
                ("E = 2000.0", "E = 20000.0"),
                ("fracture = true", "fracture = false"),
                ("fixed_steps = 4", "fixed_steps = 2"),
                ("steps = 12", "steps = 80"),
                ("output_every = 4", "output_every = 20"),
            ],
        );
        let t0 = std::time::Instant::now();
        let (o, _out, err) = launch("start", &dir);
        let wall = t0.elapsed().as_secs_f64();
        let line = if o.status.success() {
            let csv = std::fs::read_to_string(dir.join("output/broken_bonds.csv")).unwrap();
            let ke: Vec<f64> = csv
                .lines()
                .skip(1)
                .map(|l| l.split(',').nth(5).unwrap().parse().unwrap())
                .collect();
            let max = ke.iter().cloned().fold(0.0, f64::max);
            format!(
                "rho_s/rho_f = {rho}: stable for 80 steps ({wall:.1} s), solid kinetic energy \
                 max {max:.3e}, last {:.3e}",
                ke.last().unwrap()
            )
        } else {
            assert_eq!(o.status.code(), Some(1), "{err}");
            assert!(err.contains("added-mass instability"), "{err}");
            format!("rho_s/rho_f = {rho}: STOPPED:\n{err}")
        };
        if rho == "800.0" {
            assert!(
                o.status.success(),
                "rho_s/rho_f = 800 must be stable: {err}"
            );
        }
        println!("{line}");
        lines.push(line);
        let _ = std::fs::remove_dir_all(&dir);
    }
    let _ = lines;
}

/// Runs `configs/thesis-ablator` (its case file through `edit`, the test's programs) for
/// `steps` steps in a new temporary folder; returns the folder and the launcher's output.
fn run_thesis(steps: usize, edit: impl Fn(String) -> String) -> (PathBuf, String) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/thesis-ablator/case.toml");
    let text = std::fs::read_to_string(src).unwrap().replace(
        "solid_program = \"solid-solver\"",
        &format!(
            "solid_program = {:?}\nfluid_program = {:?}",
            env!("CARGO_BIN_EXE_coupled-solid"),
            env!("CARGO_BIN_EXE_coupled-fluid")
        ),
    );
    let dir = std::env::temp_dir().join(format!("fsi-thesis-{}", RunId::new_unique()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("case.toml"), edit(text)).unwrap();
    let o = Command::new(e2e_tests::launcher())
        .args(["start", "--no-progress", "--steps", &steps.to_string()])
        .arg(&dir)
        .output()
        .unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    println!("{out}");
    assert!(o.status.success(), "{err}");
    (dir, out)
}

/// The fibre bench's default sub-steps (`solid-solver bench --geometry fibres`) are those the
/// thesis case's solid takes a fluid step once free: the case with its fibres free from the
/// start (`fixed_steps = 0`, so the fluid's CFL is the free phase's), two steps.
/// `cargo test --release -p e2e-tests --test coupled_real -- --ignored --nocapture thesis`
#[test]
#[ignore]
fn the_fibre_bench_takes_the_free_thesis_cases_sub_steps() {
    let (dir, _) = run_thesis(2, |t| {
        assert!(t.contains("\nfixed_steps = 23000\n"));
        t.replace("\nfixed_steps = 23000\n", "\nfixed_steps = 0\n")
    });
    let csv = std::fs::read_to_string(dir.join("output/coupling-steps.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "substeps").unwrap();
    let r: Vec<usize> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert_eq!(r.len(), 2, "{csv}");
    for k in r {
        assert_eq!(k, solid_solver::bench::THESIS_SUBSTEPS, "{csv}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The thesis case `configs/thesis-ablator` at its own settings, as the README times it
/// (`launcher start --steps N`, here 3 steps, about a minute on 2 cores): it starts, stops after
/// the steps asked with a checkpoint to resume from, and the load on the fixed block points
/// downstream at the size of the fluid's forcing integral.
/// `cargo test --release -p e2e-tests --test coupled_real -- --ignored --nocapture thesis`
#[test]
#[ignore]
fn thesis_ablator_runs_at_its_own_settings() {
    let (dir, out) = run_thesis(3, |t| t);
    assert!(out.contains("stopped after step 3 of 70000"), "{out}");
    let o_dir = dir.join("output");
    assert!(!coupler_proto::checkpoint::list(&o_dir.join("checkpoints")).is_empty());
    let (load, forcing) = last_loads(&o_dir);
    let ratio = load[0] / forcing[0];
    assert!(
        load[0] > 0.0 && (ratio - 1.0).abs() < 0.05,
        "received {load:?} / forcing {forcing:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The default case `configs/channel-fibres` end to end (about 6.5 min on 2 busy cores): it runs to
/// completion, bonds break once fracture is enabled, both VTK series have the same times, and the
/// histograms of the windows before and after fracture exist, and the load on the solid points
/// downstream at the size of the fluid's forcing integral.
/// `cargo test --release -p e2e-tests --test coupled_real -- --ignored --nocapture channel_fibres`
#[test]
#[ignore]
fn channel_fibres_default_case() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/channel-fibres/case.toml");
    let text = std::fs::read_to_string(src).unwrap().replace(
        "solid_program = \"solid-solver\"",
        &format!(
            "solid_program = {:?}\nfluid_program = {:?}",
            env!("CARGO_BIN_EXE_coupled-solid"),
            env!("CARGO_BIN_EXE_coupled-fluid")
        ),
    );
    let dir = std::env::temp_dir().join(format!("fsi-channel-fibres-{}", RunId::new_unique()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("case.toml"), text).unwrap();
    let (o, out, err) = launch("start", &dir);
    println!("{out}");
    assert!(o.status.success(), "{err}");
    let broken: u64 = out
        .lines()
        .find(|l| l.contains("broken bonds"))
        .and_then(|l| l.split(", ").last())
        .and_then(|w| w.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(broken > 0, "fracture happened: {out}");
    let o_dir = dir.join("output");
    let (tf, ts) = (
        pvd_times(&o_dir.join("fluid.pvd")),
        pvd_times(&o_dir.join("solid.pvd")),
    );
    assert_eq!(tf.len(), 10);
    assert_eq!(ts.len(), 10);
    for (a, b) in tf.iter().zip(&ts) {
        let (a, b): (f64, f64) = (a.parse().unwrap(), b.parse().unwrap());
        assert!(
            (a - b).abs() <= 1e-9 * a.abs().max(1.0),
            "same times: {tf:?} vs {ts:?}"
        );
    }
    // The histograms of the case's own ranges, each marked with σ_crit = s0 E.
    for w in ["w0004", "w0009"] {
        for h in ["stretch", "von_mises_0-2", "von_mises_0-10"] {
            for ext in ["csv", "png"] {
                assert!(
                    o_dir.join(format!("{h}_{w}.{ext}")).exists(),
                    "{h}_{w}.{ext}"
                );
            }
        }
        let csv = std::fs::read_to_string(o_dir.join(format!("von_mises_0-10_{w}.csv"))).unwrap();
        assert!(csv.contains("# marked: σ_crit = s0 E = 1.0328e0"), "{csv}");
    }
    // The shipped checkpoint cadence (300): the newest two complete checkpoints are kept.
    let case = Case::load(&dir).unwrap();
    let hash = coupler_proto::checkpoint::case_hash(&case);
    let root = o_dir.join("checkpoints");
    let kept: Vec<u64> = coupler_proto::checkpoint::list(&root)
        .into_iter()
        .map(|(n, d)| {
            coupler_proto::checkpoint::verify(&d, hash).unwrap();
            n
        })
        .collect();
    assert_eq!(kept, [900, 600]);
    // The load that reaches the fibres points downstream and is the fluid's forcing integral
    // on the block within 5 % (the forcing rule; the solid, free and breaking by now, adds the
    // inertia of the fluid it holds, rho_f V a, which at rho_s / rho_f = 800 is small; the
    // probe rule gave 0.60-0.62 on these fibres 3 cells thick).
    let (load, forcing) = last_loads(&o_dir);
    println!("last step: load {load:?}, forcing integral {forcing:?}");
    let ratio = load[0] / forcing[0];
    assert!(
        load[0] > 0.0 && (ratio - 1.0).abs() < 0.05,
        "received / forcing {ratio}"
    );
    println!("output kept in {}", o_dir.display());
}

/// The checks across sections of a shipped coupled case, from the facts each program reports.
fn shipped_case_validates(name: &str) -> Case {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name);
    let case = Case::load(&dir).unwrap_or_else(|e| panic!("{name}: {e}"));
    let c = case.coupling.as_ref().unwrap();
    assert!(c.fixed_steps < c.fracture_from && c.fracture_from < case.run.steps);
    let fluid = fluid_solver::schema::fluid_facts(case.fluid.as_ref().unwrap());
    let solid = solid_solver::schema::solid_facts(case.solid.as_ref().unwrap(), c.fracture_from);
    let mut p = coupler_proto::case::Problems::default();
    coupler_proto::facts::check_across(c, &fluid, &solid, &mut p);
    assert!(p.is_empty(), "{name}: {:?}", p.0);
    assert!(coupler_proto::facts::contains(
        &fluid.bounds.unwrap(),
        &solid.bounds.unwrap()
    ));
    assert_eq!(solid.density, Some(800.0), "{name}");
    case
}

#[test]
fn the_default_case_validates() {
    shipped_case_validates("channel-fibres");
}

/// The thesis's case at full size (SPEC section 4) in both material variants: the grid, the
/// phases and the material as SPEC gives them. Its cost is measured by `launcher start
/// configs/thesis-ablator --steps 20` (README), not here.
#[test]
fn the_thesis_cases_validate_at_spec_settings() {
    for (name, g0, s0) in [
        ("thesis-ablator", Some(9e-4), None),
        ("thesis-ablator-s0", None, Some(0.003)),
    ] {
        let case = shipped_case_validates(name);
        let f = case.fluid.as_ref().unwrap();
        assert_eq!(f.grid.n, [256, 128, 256], "{name}");
        assert_eq!(f.grid.l, [1.0, 0.5, 1.0], "{name}");
        assert_eq!(f.re, Some(500.0), "{name}");
        let c = case.coupling.as_ref().unwrap();
        assert_eq!((c.fixed_steps, case.run.steps), (23000, 70000), "{name}");
        let m = &case.solid.as_ref().unwrap().material;
        assert_eq!((m.e, m.rho, m.g0, m.s0), (1e5, 800.0, g0, s0), "{name}");
        assert!(m.fracture, "{name}");
    }
}

#[test]
fn kill_9_of_the_real_fluid_mid_run_is_noticed_and_named() {
    use std::io::BufRead;
    let dir = case_dir(
        "coupled-tiny",
        "kill",
        &[
            ("steps = 12", "steps = 100000"),
            ("output_every = 4", "output_every = 50"),
        ],
    );
    let mut child = Command::new(e2e_tests::launcher())
        .arg("start")
        .arg(&dir)
        .arg("--no-progress")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut fluid_pid = None;
    let mut line = String::new();
    let mut text = String::new();
    while fluid_pid.is_none() {
        line.clear();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "launcher ended: {text}"
        );
        text.push_str(&line);
        if line.starts_with("launcher: started the fluid ") {
            let p = line.split("(pid ").nth(1).unwrap();
            fluid_pid = Some(p[..p.find(')').unwrap()].parse::<i32>().unwrap());
        }
    }
    let t0 = std::time::Instant::now();
    while !dir.join("output/fluid_00000050.vti").exists() {
        assert!(t0.elapsed().as_secs() < 60, "the run did not get going");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    // SAFETY: kill(2) on a grandchild we started.
    unsafe { libc::kill(fluid_pid.unwrap(), libc::SIGKILL) };
    let killed = std::time::Instant::now();
    let status = child.wait().unwrap();
    let after = killed.elapsed();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut rest).unwrap();
    text.push_str(&rest);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    // Noticed by the launcher's reaping (every 50 ms; 0.12-0.14 s in all on an idle 2-core
    // VM, 1.0 s once on a loaded CI machine), not found by a timeout: the case's step deadline
    // is 60 s, and a survivor that ignored STOP would be killed after the launcher's 10 s
    // grace. 5 s lies between, with room for a slow machine on both sides.
    assert!(
        after < std::time::Duration::from_secs(5),
        "exited {after:?} after the kill"
    );
    assert!(
        err.contains("the fluid (") && err.contains("killed by signal 9 SIGKILL"),
        "{err}"
    );
    // The solid ended by itself (on the launcher's STOP, or on the death it saw first), not
    // by the launcher's kill after its grace.
    let solid = err
        .lines()
        .find(|l| l.contains("stopped the solid ("))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(solid.contains("it exited with status"), "{err}");
    assert!(
        run_files(run_id(&text)).is_empty(),
        "{:?}",
        run_files(run_id(&text))
    );
    // Every output written so far is complete.
    for entry in std::fs::read_dir(dir.join("output")).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "a temporary file is left: {name}");
        if name.ends_with(".vti") || name.ends_with(".vtp") || name.ends_with(".pvd") {
            let b = std::fs::read(&p).unwrap();
            let tail = String::from_utf8_lossy(&b[b.len().saturating_sub(40)..]).into_owned();
            assert!(tail.contains("</VTKFile>"), "{name} is complete");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// In a coupled case Δf (`solid.interface.fluid_spacing`, left at its default) is the fluid's
/// dx: with Δs = 0.025 on the tiny case's dx = 1/32, every marker's spreading volume is
/// A_h dx, not A_h Δs.
#[test]
fn the_solid_takes_the_fluid_spacing_from_the_fluid_grid() {
    let dir = case_dir(
        "coupled-tiny",
        "df",
        &[("spacing = 0.03125", "spacing = 0.025")],
    );
    let case = Case::load(&dir).unwrap();
    assert_eq!(case.solid.as_ref().unwrap().interface.fluid_spacing, 0.0);
    let facts = fluid_solver::schema::fluid_facts(case.fluid.as_ref().unwrap());
    let mut solid =
        solid_solver::coupled::coupled_solid(&case.fluid_unread(), &dir, &facts).unwrap();
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    assert!(!markers.is_empty());
    let dx = 1.0 / 32.0;
    for m in &markers {
        assert!(
            (m.volume - m.area * dx).abs() <= 1e-12 * m.volume.abs(),
            "marker {}: volume {} for area {} (dx {dx})",
            m.id,
            m.volume,
            m.area
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
