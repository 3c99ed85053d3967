//! The launcher and the iceoryx2 transport end to end, with the fake solvers of this crate
//! (they speak the real protocol through coupler-proto's `Endpoint`): runs to completion in
//! order, deaths noticed and named, no shared memory left, runs in parallel, refusals.

use coupler_proto::transport::{RunId, run_files};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

struct Case {
    dir: PathBuf,
}

impl Case {
    /// A fresh case directory with a fake-solver case.
    fn new(name: &str, steps: u64, solid_args: &[&str], fluid_args: &[&str], extra: &str) -> Case {
        let dir = std::env::temp_dir().join(format!(
            "fsi-e2e-{name}-{}-{}",
            std::process::id(),
            RunId::new_unique()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let list = |a: &[&str]| {
            a.iter()
                .map(|s| format!("{s:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let text = format!(
            r#"version = 1
description = "fake solvers: {name}"
[fluid]
re = 100.0
[fluid.grid]
n = [8, 8, 8]
l = [1.0, 1.0, 1.0]
[fluid.bc]
x_lo = {{ type = "periodic" }}
x_hi = {{ type = "periodic" }}
y_lo = {{ type = "periodic" }}
y_hi = {{ type = "periodic" }}
z_lo = {{ type = "periodic" }}
z_hi = {{ type = "periodic" }}
[fluid.time]
dt = 1e-3
[solid]
spacing = 0.1
[[solid.geometry]]
kind = "box"
min = [0.2, 0.2, 0.2]
max = [0.6, 0.6, 0.6]
[solid.material]
E = 1.0
rho = 800.0
s0 = 0.01
[coupling]
solid_program = {solid:?}
solid_args = [{sa}]
fluid_program = {fluid:?}
fluid_args = [{fa}]
fixed_steps = 3
fracture_from = 6
startup_deadline_s = 20
step_deadline_s = 10
{extra}
[run]
steps = {steps}
output_every = 5
"#,
            solid = env!("CARGO_BIN_EXE_fake-solid"),
            fluid = env!("CARGO_BIN_EXE_fake-fluid"),
            sa = list(solid_args),
            fa = list(fluid_args),
        );
        std::fs::write(dir.join("case.toml"), text).unwrap();
        Case { dir }
    }

    fn out(&self, f: &str) -> PathBuf {
        self.dir.join("output").join(f)
    }

    /// Writes the shell script `name` (text `body`) into the case folder, executable, and
    /// makes it the case's solid program.
    fn solid_script(&self, name: &str, body: &str) {
        use std::os::unix::fs::PermissionsExt;
        let script = self.dir.join(name);
        std::fs::write(&script, body).unwrap();
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        edit(
            self,
            &format!("solid_program = {:?}", env!("CARGO_BIN_EXE_fake-solid")),
            &format!("solid_program = \"./{name}\""),
        );
    }

    fn start(&self) -> std::process::Child {
        Command::new(e2e_tests::launcher())
            .arg("start")
            .arg(&self.dir)
            .arg("--no-progress")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    fn run(&self) -> Output {
        self.start().wait_with_output().unwrap()
    }

    /// `run`, timed from the start (the launcher built before the clock starts): the exit
    /// code, how long it took, stdout and stderr.
    fn timed_run(&self) -> (Option<i32>, Duration, String, String) {
        let _ = e2e_tests::launcher();
        let t0 = Instant::now();
        let o = self.run();
        let took = t0.elapsed();
        let (out, err) = text(&o);
        (o.status.code(), took, out, err)
    }

    /// `launcher SUB [ARGS] CASE_DIR`, waited for.
    fn launch(&self, sub: &str, args: &[&str]) -> Output {
        launch_at(sub, args, &self.dir)
    }

    /// Waits until the output file `f` exists (the run got going), at most 20 s.
    fn wait_for(&self, f: &str) {
        let t0 = Instant::now();
        while !self.out(f).exists() {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the run did not get going: no {f}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// `launcher SUB [ARGS] PATH`, waited for (stdout and stderr captured).
fn launch_at(sub: &str, args: &[&str], path: &Path) -> Output {
    Command::new(e2e_tests::launcher())
        .arg(sub)
        .args(args)
        .arg(path)
        .output()
        .unwrap()
}

impl Drop for Case {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The run id the launcher printed.
fn run_id(stdout: &str) -> RunId {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("launcher: run "))
        .unwrap_or_else(|| panic!("no run line in {stdout:?}"));
    RunId::parse(&line["launcher: run ".len()..][..16]).unwrap()
}

/// The STEP lines of a fake's record: (n, flags).
fn steps_seen(path: &Path) -> Vec<(u64, u32)> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| l.starts_with("STEP "))
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(w.len(), 5, "a complete line: {l:?}");
            (w[1].parse().unwrap(), w[4].parse().unwrap())
        })
        .collect()
}

#[test]
fn a_run_completes_with_every_step_in_order_and_the_phases() {
    let case = Case::new(
        "complete",
        12,
        &["--markers", "500", "--dt", "2.5e-4"],
        &[],
        "",
    );
    let o = case.run();
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let run = run_id(&out);
    assert!(out.contains("run finished: 12 steps"), "{out}");
    for who in ["fluid", "solid"] {
        let seen = steps_seen(&case.out(&format!("fake-{who}-steps.txt")));
        let expected: Vec<(u64, u32)> = (0..12)
            .map(|n| {
                let fixed = if n < 3 { 1 } else { 0 };
                let frac = if n >= 6 { 2 } else { 0 };
                (n, fixed | frac)
            })
            .collect();
        assert_eq!(
            seen, expected,
            "{who} saw every step in order with its phase"
        );
        // Outputs at t = 0 and after steps 5 and 10, and at the end (12).
        for k in 0..4 {
            let f = case.out(&format!("fake-{who}-{k:04}.txt"));
            let t = std::fs::read_to_string(&f).unwrap();
            assert!(t.starts_with("step "), "{}: {t:?}", f.display());
        }
        assert!(!case.out(&format!("fake-{who}-0004.txt")).exists());
    }
    // R = ceil(1e-3 / 2.5e-4) = 4 sub-steps per step, reported in the summary.
    assert!(out.contains("4 sub-steps"), "{out}");
    let csv = std::fs::read_to_string(case.out("coupling-steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), 13);
    assert!(run_files(run).is_empty(), "{:?}", run_files(run));
}

fn kill_test(victim: &str) {
    let die = ["--die-at-step", "8", "--work-ms", "5"];
    let (sa, fa): (Vec<&str>, Vec<&str>) = if victim == "fluid" {
        (vec!["--work-ms", "5"], die.to_vec())
    } else {
        (die.to_vec(), vec!["--work-ms", "5"])
    };
    let case = Case::new(&format!("kill-{victim}"), 1000, &sa, &fa, "");
    let child = case.start();
    let o = child.wait_with_output().unwrap();
    let exited = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "stdout:\n{out}\nstderr:\n{err}");
    let died: u128 = std::fs::read_to_string(case.out(&format!("died-at-{victim}")))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let after = Duration::from_nanos((exited - died) as u64);
    // Noticed by the reaping (every 50 ms), the other stopped and reaped, shared memory
    // removed: well under the 10 s step deadline that would find a death nobody noticed, and
    // the launcher's 10 s grace before it kills a survivor (5 s leaves a loaded CI machine,
    // where a real run's kill once took 1.0 s, room on both sides).
    assert!(
        after < Duration::from_secs(5),
        "launcher exited {after:?} after the death"
    );
    assert!(
        err.contains(&format!("the {victim} (")) && err.contains("killed by signal 9 SIGKILL"),
        "names the victim and why: {err}"
    );
    assert!(err.contains("during step 8"), "{err}");
    let other = if victim == "fluid" { "solid" } else { "fluid" };
    assert!(err.contains(&format!("stopped the {other} (")), "{err}");
    let run = run_id(&out);
    assert!(run_files(run).is_empty(), "left: {:?}", run_files(run));
    // Files written so far are complete: every record line parses, outputs 0 and 1 exist.
    for who in ["fluid", "solid"] {
        let seen = steps_seen(&case.out(&format!("fake-{who}-steps.txt")));
        let n: Vec<u64> = seen.iter().map(|s| s.0).collect();
        assert!(n.len() >= 8 && n.len() <= 9, "{who}: {n:?}");
        assert!(n.iter().enumerate().all(|(i, &s)| s == i as u64));
        assert!(case.out(&format!("fake-{who}-0001.txt")).exists());
    }
}

#[test]
fn kill_9_of_the_fluid_is_noticed_named_and_cleaned_up() {
    kill_test("fluid");
}

#[test]
fn kill_9_of_the_solid_is_noticed_named_and_cleaned_up() {
    kill_test("solid");
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let a = Case::new(
        "par-a",
        40,
        &["--markers", "300", "--work-ms", "2"],
        &[],
        "",
    );
    let b = Case::new(
        "par-b",
        30,
        &["--markers", "700", "--work-ms", "2"],
        &[],
        "",
    );
    let (ca, cb) = (a.start(), b.start());
    let (oa, ob) = (
        ca.wait_with_output().unwrap(),
        cb.wait_with_output().unwrap(),
    );
    for (o, c, n, m) in [(&oa, &a, 40, 300), (&ob, &b, 30, 700)] {
        let (out, err) = text(o);
        assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
        assert!(out.contains(&format!("{m} interface markers")), "{out}");
        for who in ["fluid", "solid"] {
            let seen = steps_seen(&c.out(&format!("fake-{who}-steps.txt")));
            assert_eq!(seen.len(), n);
        }
        assert!(run_files(run_id(&out)).is_empty());
    }
    assert_ne!(run_id(&text(&oa).0), run_id(&text(&ob).0));
}

#[test]
fn a_missing_solid_program_is_refused_before_anything_starts() {
    let case = Case::new("nosolid", 5, &[], &[], "");
    let toml = std::fs::read_to_string(case.dir.join("case.toml")).unwrap();
    let toml = toml.replace(env!("CARGO_BIN_EXE_fake-solid"), "./no-such-solver");
    let toml = toml.replace("fixed_steps = 3", "fixed_steps = 9");
    std::fs::write(case.dir.join("case.toml"), toml).unwrap();
    for sub in ["check", "start"] {
        let o = case.launch(sub, &[]);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{sub}: {out}{err}");
        // Every problem at once: the program and the phases.
        assert!(err.contains("2 problem(s)"), "{err}");
        assert!(
            err.contains("coupling.solid_program = \"./no-such-solver\"")
                && err.contains("no-such-solver does not exist"),
            "{err}"
        );
        assert!(err.contains("coupling.fracture_from = 6: expected >= coupling.fixed_steps = 9"));
        assert!(!case.dir.join("output").exists(), "nothing started");
    }
}

#[test]
fn a_peer_of_another_protocol_version_is_refused_by_name() {
    let other = (coupler_proto::messages::PROTOCOL_VERSION + 1).to_string();
    let case = Case::new("proto", 5, &["--protocol", &other], &[], "");
    let o = case.run();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(
        err.contains("the solid (")
            && err.contains(&format!(
                "speaks coupler protocol version {other}, this launcher speaks version {}",
                coupler_proto::messages::PROTOCOL_VERSION
            )),
        "{err}"
    );
    assert!(run_files(run_id(&out)).is_empty());
    assert!(
        !case.out("fake-fluid-steps.txt").exists(),
        "no step was taken"
    );
}

#[test]
fn a_failing_solver_is_named_with_its_message_and_the_added_mass_hint() {
    for rho in ["800.0", "50.0", "2.0"] {
        let case = Case::new("fail", 20, &["--fail-at-step", "4"], &[], "");
        let toml = std::fs::read_to_string(case.dir.join("case.toml")).unwrap();
        let toml = toml.replace("rho = 800.0", &format!("rho = {rho}"));
        std::fs::write(case.dir.join("case.toml"), toml).unwrap();
        let o = case.run();
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{out}{err}");
        assert!(
            err.contains("the solid (") && err.contains("failed at step 4"),
            "{err}"
        );
        assert!(err.contains("fake solid fails at step 4 as asked"), "{err}");
        // The hint only where the density ratio is low enough for the added-mass instability:
        // below 200 under the default forcing rule (the case has no [fluid.ibm]), which the
        // hint then names.
        assert_eq!(
            err.contains("added-mass instability"),
            rho != "800.0",
            "rho_s/rho_f = {rho}: {err}"
        );
        assert_eq!(
            err.contains(
                "under [fluid.ibm] load = \"forcing\" a free body below rho_s/rho_f = 200"
            ) && err.contains("pair damping holds them"),
            rho != "800.0",
            "rho_s/rho_f = {rho}: {err}"
        );
        assert!(err.contains("stopped the fluid ("), "{err}");
        assert!(run_files(run_id(&out)).is_empty());
    }
}

#[test]
fn ctrl_c_stops_both_and_leaves_nothing() {
    let case = Case::new("sigint", 100000, &["--work-ms", "2"], &[], "");
    let child = case.start();
    let pid = child.id() as i32;
    case.wait_for("fake-solid-0001.txt");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(130), "{out}{err}");
    assert!(err.contains("interrupted by SIGINT"), "{err}");
    assert!(err.contains("at step "), "{err}");
    assert!(err.contains("stopped the solid (") && err.contains("stopped the fluid ("));
    assert!(
        err.contains("exited with status 0"),
        "both stopped cleanly: {err}"
    );
    assert!(run_files(run_id(&out)).is_empty());
}

/// The cost of the exchange alone: fake solvers that do no work, n markers each way, 300 steps.
/// Prints the launcher's per-step medians (wall = fluid + solid + exchange).
/// `cargo test --release -p e2e-tests --test launcher_fakes -- --ignored --nocapture exchange`
#[test]
#[ignore]
fn exchange_cost_per_step() {
    for n in ["1", "1000", "100000"] {
        let case = Case::new(&format!("bench{n}"), 300, &["--markers", n], &[], "");
        let o = case.run();
        let (out, err) = text(&o);
        assert!(o.status.success(), "{out}{err}");
        let line = out
            .lines()
            .find(|l| l.contains("medians of the parts"))
            .unwrap();
        println!("markers {n:>6}: {}", line.trim());
    }
}

#[test]
fn solvers_stop_on_their_own_when_the_launcher_is_killed() {
    let case = Case::new("orphans", 100000, &["--work-ms", "2"], &[], "");
    let mut child = case.start();
    case.wait_for("fake-solid-0001.txt");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let o = {
        let _ = child.wait();
        let mut s = String::new();
        use std::io::Read;
        child.stdout.take().unwrap().read_to_string(&mut s).unwrap();
        s
    };
    let pids = solver_pids(&o);
    assert_eq!(pids.len(), 2, "{o}");
    // Each solver notices its parent is gone within POLL (250 ms) and exits.
    for pid in pids {
        wait_gone(pid, Duration::from_secs(2));
    }
    for who in ["solid", "fluid"] {
        let log = std::fs::read_to_string(case.out(&format!("{who}.log"))).unwrap();
        // Either it saw its parent change, or the other solver's exit cleaned up the dead
        // launcher's node first, which rang its bell.
        assert!(
            (log.contains("the launcher (pid") && log.contains("is gone"))
                || log.contains("a peer of this run died"),
            "{who}: {log}"
        );
    }
    // The killed launcher could not clean up; the next launcher start removes its files (this
    // one, or one of a test running beside it: each start removes every stale run).
    let old = run_id(&o);
    let next = Case::new("orphans-next", 3, &[], &[], "");
    let o = next.run();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        run_files(old).is_empty() && !coupler_proto::transport::owner_file(old).exists(),
        "left: {:?}",
        run_files(old)
    );
    assert!(run_files(run_id(&out)).is_empty());
}

/// The pids of the solvers the launcher reported starting.
fn solver_pids(stdout: &str) -> Vec<i32> {
    stdout
        .lines()
        .filter(|l| l.starts_with("launcher: started the "))
        .map(|l| {
            let p = l.split("(pid ").nth(1).unwrap();
            p[..p.find(')').unwrap()].parse().unwrap()
        })
        .collect()
}

/// Waits until process `pid` is gone (or a zombie: an orphan's zombie waits for init to reap
/// it), at most `limit`.
fn wait_gone(pid: i32, limit: Duration) {
    let t0 = Instant::now();
    loop {
        // Gone or a zombie (its launcher, its parent, was killed and did not reap it).
        if !coupler_proto::transport::pid_alive(pid) {
            return;
        }
        assert!(t0.elapsed() < limit, "pid {pid} still runs");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// What a resumed fake run must reproduce: each fake's record of commands and its outputs,
/// and coupling-steps.csv without the timing columns.
fn fake_outputs(case: &Case) -> std::collections::BTreeMap<String, String> {
    let mut m = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(case.dir.join("output")).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
        if name.starts_with("fake-") && !name.ends_with(".pid") {
            m.insert(name, text);
        } else if name == "coupling-steps.csv" {
            let rows = text
                .lines()
                .map(|l| {
                    let f: Vec<&str> = l.split(',').collect();
                    format!("{},{}\n", f[..3].join(","), f[7..].join(","))
                })
                .collect();
            m.insert(name, rows);
        }
    }
    m
}

fn edit(case: &Case, from: &str, to: &str) {
    let f = case.dir.join("case.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    assert!(text.contains(from), "{from:?} not in the case");
    std::fs::write(&f, text.replace(from, to)).unwrap();
}

/// A fake case of 30 steps with a checkpoint every 10 and the victim's knobs.
fn checkpointed(name: &str, solid: &[&str], fluid: &[&str]) -> Case {
    let case = Case::new(name, 30, solid, fluid, "");
    edit(
        &case,
        "output_every = 5\n",
        "output_every = 5\ncheckpoint_every = 10\n",
    );
    case
}

/// kill -9 of a solver, or of the launcher, between checkpoints (at step 15, after the
/// checkpoint of step 10), then `launcher resume`: the same outputs, records and CSV rows as
/// the run that never stopped.
fn resume_after_kill(victim: &str) {
    let whole = checkpointed("ck-whole", &["--work-ms", "2"], &[]);
    let o = whole.run();
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    let reference = fake_outputs(&whole);
    assert!(
        reference.contains_key("fake-solid-0006.txt"),
        "{reference:?}"
    );
    let die = "\"--die-at-step\", \"15\"";
    let case = match victim {
        "solid" => checkpointed("ck-solid", &["--work-ms", "2", "--die-at-step", "15"], &[]),
        "fluid" => checkpointed("ck-fluid", &["--work-ms", "2"], &["--die-at-step", "15"]),
        _ => checkpointed("ck-launcher", &["--work-ms", "20"], &[]),
    };
    if victim == "launcher" {
        let mut child = case.start();
        let t0 = Instant::now();
        let manifest = case.out("checkpoints/step_00000010/MANIFEST.toml");
        let record = case.out("fake-solid-steps.txt");
        // Past the checkpoint of step 10, before the next one.
        while !manifest.exists() || !record.exists() || steps_seen(&record).len() < 14 {
            assert!(t0.elapsed() < Duration::from_secs(20), "no checkpoint");
            std::thread::sleep(Duration::from_millis(5));
        }
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
        let _ = child.wait();
        let mut s = String::new();
        use std::io::Read;
        child.stdout.take().unwrap().read_to_string(&mut s).unwrap();
        for pid in solver_pids(&s) {
            wait_gone(pid, Duration::from_secs(3));
        }
        let seen = steps_seen(&case.out("fake-solid-steps.txt"));
        assert!(
            seen.len() > 10 && seen.len() < 30,
            "killed mid-run: {}",
            seen.len()
        );
    } else {
        let o = case.run();
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "stdout:\n{out}\nstderr:\n{err}");
        assert!(err.contains("during step 15"), "{err}");
        // The same case without the knob that killed it.
        let f = case.dir.join("case.toml");
        let before = std::fs::read_to_string(&f).unwrap();
        let after = before.replace(&format!(", {die}"), "").replace(die, "");
        assert_ne!(before, after);
        std::fs::write(&f, after).unwrap();
    }
    let o = case.launch("resume", &["--no-progress"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    // From the checkpoint of step 10 (or of step 20, should a slow machine have let the
    // launcher reach it before the kill).
    assert!(
        out.contains("resumed at step 10 of 30")
            || (victim == "launcher" && out.contains("resumed at step 20 of 30")),
        "{out}"
    );
    let got = fake_outputs(&case);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        reference.keys().collect::<Vec<_>>()
    );
    for (k, v) in &reference {
        assert_eq!(
            &got[k], v,
            "{k} differs after kill -9 of the {victim} and resume"
        );
    }
}

#[test]
fn resume_after_kill_9_of_the_solid_gives_the_same_outputs() {
    resume_after_kill("solid");
}

#[test]
fn resume_after_kill_9_of_the_fluid_gives_the_same_outputs() {
    resume_after_kill("fluid");
}

#[test]
fn resume_after_kill_9_of_the_launcher_gives_the_same_outputs() {
    resume_after_kill("launcher");
}

/// A run whose solid would need more sub-steps than `coupling.max_substeps` stops at that
/// step with a message naming the step, the sub-step count and the limit.
#[test]
fn a_step_beyond_max_substeps_stops_the_run_with_the_figures() {
    // The fluid's dt 1e-3 over the fake solid's dt_s 1e-5: R = 100 from step 3 (the first
    // free one) on, above a limit of 50.
    let case = Case::new("substeps", 10, &["--dt", "1e-5"], &[], "max_substeps = 50");
    let o = case.run();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        err.contains("step 3: dt = 1e-3 needs R = 100 solid sub-steps")
            && err.contains("coupling.max_substeps = 50"),
        "{err}"
    );
    assert_eq!(steps_seen(&case.out("fake-solid-steps.txt")).len(), 3);
    assert!(run_files(run_id(&out)).is_empty());
}

/// The fake solvers' outputs without the records of checkpoints (a stopped and resumed run
/// writes more of them than one that went through).
fn without_checkpoints(m: std::collections::BTreeMap<String, String>) -> Vec<(String, String)> {
    m.into_iter()
        .map(|(k, v)| {
            let v = v
                .lines()
                .filter(|l| !l.starts_with("CHECKPOINT"))
                .map(|l| format!("{l}\n"))
                .collect();
            (k, v)
        })
        .collect()
}

/// Ctrl-C with checkpoints on: the step under way is finished, a checkpoint of the next step
/// written, both solvers stop cleanly (exit 130, named), and `launcher resume` ends with the
/// same outputs, records and CSV rows as the run that was never interrupted.
#[test]
fn ctrl_c_writes_a_checkpoint_that_resumes_to_the_same_outputs() {
    let make = |name: &str| {
        let case = Case::new(name, 60, &["--work-ms", "5"], &[], "");
        edit(
            &case,
            "output_every = 5\n",
            "output_every = 5\ncheckpoint_every = 1000\n",
        );
        case
    };
    let whole = make("sig-whole");
    assert!(whole.run().status.success());
    let reference = fake_outputs(&whole);
    let case = make("sig-stop");
    let child = case.start();
    case.wait_for("fake-solid-0002.txt");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(130), "{out}{err}");
    assert!(
        err.contains("interrupted by SIGINT") && err.contains("is written: `launcher resume"),
        "{err}"
    );
    assert!(
        err.contains("exited with status 0"),
        "both stopped cleanly: {err}"
    );
    assert!(run_files(run_id(&out)).is_empty());
    let at: u64 = err
        .split("interrupted by SIGINT")
        .nth(1)
        .and_then(|r| r.split("at step ").nth(1))
        .and_then(|r| r.split(';').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!((10..60).contains(&at), "stopped mid-run: {at}");
    let o = case.launch("resume", &["--no-progress"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains(&format!("resumed at step {at} of 60")),
        "{out}"
    );
    // The same, but for the record of the extra checkpoint the stop wrote.
    let (got, want) = (
        without_checkpoints(fake_outputs(&case)),
        without_checkpoints(reference),
    );
    assert_eq!(got.len(), want.len());
    for ((k, a), (_, b)) in got.iter().zip(&want) {
        assert!(a == b, "{k} differs after Ctrl-C and resume");
    }
}

/// `start --steps k` runs k steps, writes a checkpoint after the last and exits 0 with its
/// summary; `resume --steps k` runs k more; a plain `resume` finishes the case. The outputs
/// and records are those of the run that went through at once (but for the records of the
/// extra checkpoints). `--steps 0` is refused by the command line.
#[test]
fn steps_on_the_command_line_cut_a_run_into_sessions_that_resume_to_the_same_outputs() {
    let make = |name: &str| {
        let case = Case::new(name, 30, &[], &[], "");
        edit(
            &case,
            "output_every = 5\n",
            "output_every = 5\ncheckpoint_every = 1000\n",
        );
        case
    };
    let whole = make("steps-whole");
    assert!(whole.run().status.success());
    let reference = fake_outputs(&whole);
    let case = make("steps-cut");
    let o = case.launch("start", &["--no-progress", "--steps", "12"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains("stopped after step 12 of 30 as --steps asked")
            && out.contains("launcher resume"),
        "{out}"
    );
    assert_eq!(steps_seen(&case.out("fake-solid-steps.txt")).len(), 12);
    let o = case.launch("resume", &["--no-progress", "--steps", "9"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains("resumed at step 12 of 30") && out.contains("stopped after step 21 of 30"),
        "{out}"
    );
    let o = case.launch("resume", &["--no-progress"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("resumed at step 21 of 30"), "{out}");
    assert!(!out.contains("as --steps asked"), "{out}");
    let (got, want) = (
        without_checkpoints(fake_outputs(&case)),
        without_checkpoints(reference),
    );
    assert_eq!(got.len(), want.len());
    for ((k, a), (_, b)) in got.iter().zip(&want) {
        assert!(a == b, "{k} differs after three sessions");
    }
    let o = case.launch("start", &["--steps", "0", "--replace"]);
    let (_, err) = text(&o);
    assert!(!o.status.success() && err.contains("--steps"), "{err}");
}

/// A case is a directory: a file path is refused before anything starts, naming the directory
/// to give instead; an output folder outside the case directory is refused too.
#[test]
fn a_case_file_path_and_an_output_dir_outside_the_case_are_refused() {
    let case = Case::new("casefile", 5, &[], &[], "");
    let other = case.dir.join("x.toml");
    std::fs::copy(case.dir.join("case.toml"), &other).unwrap();
    for sub in ["check", "start"] {
        let o = launch_at(sub, &[], &other);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{sub}: {out}{err}");
        assert!(
            err.contains("x.toml is a file: a case is a directory holding case.toml")
                && err.contains(&format!("`{}`", case.dir.display())),
            "{err}"
        );
    }
    for bad in ["../elsewhere", "/tmp/abs-out", "out/../../up"] {
        edit(&case, "[run]\n", &format!("[run]\noutput_dir = {bad:?}\n"));
        let o = case.launch("check", &[]);
        let (_, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{bad}: {err}");
        assert!(
            err.contains(&format!(
                "run.output_dir = {bad:?}: expected a non-empty path inside the case directory"
            )),
            "{err}"
        );
        edit(&case, &format!("[run]\noutput_dir = {bad:?}\n"), "[run]\n");
    }
    assert!(!case.dir.join("output").exists(), "nothing started");
}

/// An output folder holds one run: a second `start` is refused while an earlier run's outputs
/// are there (`--replace` deletes them first), and a second launcher is refused while the
/// first runs, naming its pid.
#[test]
fn an_output_folder_holds_one_run() {
    let case = Case::new("onerun", 6, &[], &[], "");
    assert!(case.run().status.success());
    std::fs::write(case.out("old-note.txt"), "from the first run").unwrap();
    let start = |extra: &[&str]| case.launch("start", &[extra, &["--no-progress"]].concat());
    let o = start(&[]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(
        err.contains("holds an earlier run's outputs")
            && err.contains("launcher resume")
            && err.contains("--replace"),
        "{err}"
    );
    assert!(case.out("old-note.txt").exists(), "nothing deleted");
    let o = start(&["--replace"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        !case.out("old-note.txt").exists(),
        "the earlier outputs are gone"
    );
    assert!(case.out("fake-solid-0001.txt").exists());
    // Two launchers on one folder.
    let long = Case::new("onerun-live", 100000, &["--work-ms", "2"], &[], "");
    let first = long.start();
    long.wait_for("fake-solid-0001.txt");
    let o = long.launch("start", &["--replace"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(
        err.contains(&format!(
            "is in use by the launcher with pid {}",
            first.id()
        )),
        "{err}"
    );
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(first.id() as i32, libc::SIGINT) };
    let o = first.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130));
    assert!(
        !long.out(".launcher.lock").exists(),
        "the lock goes with the run"
    );
}

/// A solid program that is a wrapper script (its solver a grandchild of the launcher) and
/// hangs: the launcher names it, stops it after the step deadline, and nothing of its process
/// tree outlives the launcher.
#[test]
fn a_hung_solver_behind_a_wrapper_script_is_stopped_with_its_children() {
    let case = Case::new("wrapper", 20, &["--work-ms", "60000"], &[], "");
    case.solid_script(
        "solid-wrapper.sh",
        &format!(
            "#!/bin/sh\n# runs the solver as a child, not with exec\n{:?} \"$@\"\necho done >&2\n",
            env!("CARGO_BIN_EXE_fake-solid")
        ),
    );
    edit(&case, "step_deadline_s = 10", "step_deadline_s = 1");
    let t0 = Instant::now();
    let o = case.run();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        err.contains("the solid (") && err.contains("sent no answer to STEP 0"),
        "the one that did not answer is named: {err}"
    );
    assert!(t0.elapsed() < Duration::from_secs(8), "{:?}", t0.elapsed());
    let pid: i32 = std::fs::read_to_string(case.out("fake-solid.pid"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    wait_gone(pid, Duration::from_secs(1));
}

/// A solver frozen (SIGSTOP) at the start of step 5 while the other waits for its data: the
/// launcher names the frozen one, not the one waiting for it (which says what it waits for),
/// stops the run within 2 s after the step deadline, and the waiting one stops cleanly.
fn frozen_test(victim: &str) {
    let freeze = ["--freeze-at-step", "5"];
    let (sa, fa): (&[&str], &[&str]) = if victim == "fluid" {
        (&[], &freeze)
    } else {
        (&freeze, &[])
    };
    let case = Case::new(&format!("frozen-{victim}"), 1000, sa, fa, "");
    edit(&case, "step_deadline_s = 10", "step_deadline_s = 1");
    let (code, took, out, err) = case.timed_run();
    assert_eq!(code, Some(1), "{out}{err}");
    let other = if victim == "fluid" { "solid" } else { "fluid" };
    let awaited = if victim == "fluid" {
        "tractions from the fluid"
    } else {
        "markers from the solid"
    };
    let line = err
        .lines()
        .find(|l| l.contains("sent no answer to STEP 5 within 1 s"))
        .unwrap_or_else(|| panic!("no hang named: {err}"));
    let named = line.split(" (").next().unwrap();
    assert!(
        named.ends_with(&format!("the {victim}")),
        "the frozen {victim} is named: {line}"
    );
    assert!(
        line.contains(&format!("(the {other} was waiting for {awaited})")),
        "{line}"
    );
    // Start-up and five quick steps, the 1 s deadline, then at most 2 s to stop everything.
    eprintln!("{victim} frozen: the launcher took {took:?}:\n{err}");
    assert!(took < Duration::from_secs(4), "the launcher took {took:?}");
    assert!(
        err.contains(&format!("stopped the {other} (")) && err.contains("exited with status 0"),
        "the waiting one stops cleanly: {err}"
    );
    for pid in solver_pids(&out) {
        wait_gone(pid, Duration::from_millis(500));
    }
    assert!(run_files(run_id(&out)).is_empty());
}

#[test]
fn a_frozen_fluid_is_named_not_the_solid_waiting_for_its_tractions() {
    frozen_test("fluid");
}

#[test]
fn a_frozen_solid_is_named_not_the_fluid_waiting_for_its_markers() {
    frozen_test("solid");
}

/// The disk fills in the middle of a run (the case lives on a 1 MiB tmpfs, filled up once
/// the run has written its second output): the solver whose write failed is named with the
/// cause, the launcher's own failed write of coupling-steps.csv is said too, no `.tmp` is
/// left, every file written before is whole, and nothing outlives the run. The tmpfs needs a
/// mount namespace (`unshare -rm`); where the machine allows none the test says so and
/// passes, unless `FSI_REQUIRE_TMPFS=1`.
#[test]
fn a_full_disk_is_named_and_leaves_whole_files_and_no_temporaries() {
    let case = Case::new("disk-full", 1_000_000, &["--work-ms", "1"], &[], "");
    let (mnt, res) = (case.dir.join("mnt"), case.dir.join("result"));
    std::fs::create_dir_all(&mnt).unwrap();
    std::fs::create_dir_all(&res).unwrap();
    let script = r#"
set -u
M=$1; C=$2; R=$3; L=$4
mount -t tmpfs -o size=1m fsi-disk-full "$M" || exit 97
mkdir "$M/case" && cp "$C/case.toml" "$M/case/"
"$L" start "$M/case" --no-progress >"$R/out.txt" 2>"$R/err.txt" &
pid=$!
i=0
while [ ! -e "$M/case/output/fake-solid-0001.txt" ] && [ $i -lt 2000 ]; do
  sleep 0.01; i=$((i + 1))
done
dd if=/dev/zero of="$M/filler" bs=4096 2>/dev/null
wait $pid; echo $? >"$R/code"
find "$M/case" -name '*.tmp' >"$R/tmps"
rm -f "$M/filler"
cp -r "$M/case/output" "$R/output"
"#;
    let _ = e2e_tests::launcher();
    let st = Command::new("unshare")
        .args(["-rm", "sh", "-c", script, "sh"])
        .args([&mnt, &case.dir, &res, &e2e_tests::launcher()])
        .status();
    let code = st.as_ref().ok().and_then(|s| s.code());
    if !res.join("code").exists() {
        let why = format!("cannot mount a tmpfs here (unshare -rm ...: {st:?})");
        assert!(
            std::env::var("FSI_REQUIRE_TMPFS").as_deref() != Ok("1"),
            "{why}"
        );
        eprintln!("skipped: {why}");
        return;
    }
    assert_eq!(code, Some(0), "the script");
    let read = |f: &str| std::fs::read_to_string(res.join(f)).unwrap();
    let (out, err) = (read("out.txt"), read("err.txt"));
    assert_eq!(read("code").trim(), "1", "{out}{err}");
    assert!(
        err.contains("failed at step")
            && err.contains("/output/fake-")
            && err.contains(".txt: No space left on device"),
        "the solver that could not write is named with the cause: {err}"
    );
    assert!(
        err.contains("and cannot write") && err.contains("coupling-steps.csv: No space left"),
        "the launcher's own failed write is said: {err}"
    );
    assert_eq!(read("tmps"), "", "temporaries left");
    // What was written before the disk filled is whole.
    for who in ["fluid", "solid"] {
        for k in 0..2 {
            let f = format!("output/fake-{who}-{k:04}.txt");
            let t = read(&f);
            assert!(t.starts_with("step ") && t.ends_with('\n'), "{f}: {t:?}");
        }
        let seen = steps_seen(&res.join(format!("output/fake-{who}-steps.txt")));
        assert!(seen.len() >= 5, "{who}: {} steps", seen.len());
    }
    for pid in solver_pids(&out) {
        wait_gone(pid, Duration::from_millis(500));
    }
    assert!(run_files(run_id(&out)).is_empty());
}

/// A solid program of another code, here a short script that implements only `check
/// --facts`, with its own `[solid]` schema: `launcher check` shows its refusal of a bad key
/// (and none of our schema's objections) before anything starts; a case it accepts passes,
/// with its notes, and the launcher's checks across sections use its facts and name its keys.
#[test]
fn a_solid_of_another_code_is_checked_by_its_own_check() {
    let case = Case::new("other-solid", 5, &[], &[], "");
    case.solid_script(
        "other-solid.sh",
        &format!(
            r#"#!/bin/sh
# A solid solver of another code: only `check CASE_DIR --facts`.
[ "$1" = check ] && [ "$3" = --facts ] || {{ echo "other-solid: only check" >&2; exit 3; }}
if grep -q '^lattice = "hexagonal"' "$2/case.toml"; then
  echo 'solid.lattice = "hexagonal": expected "cubic" (the only lattice this code builds)' >&2
  exit 2
fi
h=$(sed -n 's/^h = //p' "$2/case.toml")
cat <<END
role = "solid"
protocol = {protocol}
spacing = $h
bounds = [[0.25, 0.25, 0.25], [0.5, 0.5, 0.5]]
dt_stable = 1e-4
memory_bytes = 1e6
density = 800.0
notes = ["a solid of another code"]
[keys]
spacing = ["solid.h", "$h"]
END
"#,
            protocol = coupler_proto::messages::PROTOCOL_VERSION
        ),
    );
    let original = std::fs::read_to_string(case.dir.join("case.toml")).unwrap();
    let (head, rest) = original.split_once("[solid]").unwrap();
    let tail = &rest[rest.find("[coupling]").unwrap()..];
    let with = |solid: &str| format!("{head}[solid]\n{solid}\n{tail}");
    let check = |solid: &str| {
        std::fs::write(case.dir.join("case.toml"), with(solid)).unwrap();
        let o = case.launch("check", &[]);
        let (out, err) = text(&o);
        (o.status.code(), out, err)
    };
    let (code, _, err) = check("lattice = \"hexagonal\"\nh = 0.1");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("solid = refused by `")
            && err.contains(
                "solid.lattice = \"hexagonal\": expected \"cubic\" (the only lattice this code builds)"
            ),
        "{err}"
    );
    assert!(
        !err.contains("unknown field") && !err.contains("solid.material"),
        "our schema has no say in [solid]: {err}"
    );
    assert!(!case.dir.join("output").exists(), "nothing started");
    let (code, out, err) = check("lattice = \"cubic\"\nh = 0.1");
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(
        out.contains(": ok (") && out.contains("  a solid of another code"),
        "{out}"
    );
    assert!(
        out.contains(
            "  solid: spacing 1.000e-1, particles in [0.25, 0.25, 0.25]..[0.5, 0.5, 0.5], \
             dt_s 1.000e-4, about 1.0 MiB"
        ) && out.contains("  fluid: spacing 1.250e-1, box [0.0, 0.0, 0.0]..[1.0, 1.0, 1.0]"),
        "each program's facts in a line: {out}"
    );
    // Its facts feed the checks across sections, under its own key names.
    let (code, _, err) = check("lattice = \"cubic\"\nh = 5");
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("solid.h = 5: expected a lattice spacing between 0.25 and 2 fluid cells"),
        "{err}"
    );
    // Facts that do not parse are refused by name.
    edit(&case, "h = 5", "h = \"oops\"");
    let o = case.launch("check", &[]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("printed no facts"), "{err}");
}

/// Sizes are checked before any process starts: a grid that cannot fit in memory, a horizon
/// out of range, a fluid grid far coarser than the solid's lattice, a Δf typed twice and
/// differently; too many threads are warned about.
#[test]
fn sizes_are_checked_before_anything_starts() {
    let check = |case: &Case| {
        let o = case.launch("check", &[]);
        let (_, err) = text(&o);
        (o.status.code(), err)
    };
    let cases: [(&str, &str, &str); 4] = [
        (
            "n = [8, 8, 8]",
            "n = [10000, 10000, 10000]",
            "fluid.grid.n = [10000, 10000, 10000]: expected a case that fits in memory: the fluid needs about",
        ),
        (
            "spacing = 0.1\n",
            "spacing = 0.1\nhorizon = 1e6\n",
            "solid.horizon = 1000000.0: expected m in [1, 12]",
        ),
        (
            "n = [8, 8, 8]",
            "n = [1, 1, 1]",
            "solid.spacing = 0.1: expected a lattice spacing between 0.25 and 2 fluid cells",
        ),
        (
            "[solid.material]",
            "[solid.interface]\nfluid_spacing = 0.1\n[solid.material]",
            "solid.interface.fluid_spacing = 0.1: expected absent in a coupled case (it is the fluid's dx, 1.25e-1",
        ),
    ];
    for (i, (from, to, want)) in cases.iter().enumerate() {
        let case = Case::new(&format!("sizes{i}"), 5, &[], &[], "");
        edit(&case, from, to);
        let (code, err) = check(&case);
        assert_eq!(code, Some(2), "{to}: {err}");
        assert!(err.contains(want), "{to}: {err}");
    }
    let case = Case::new("threads", 5, &[], &[], "");
    edit(&case, "re = 100.0", "re = 100.0\nthreads = 1000");
    let (code, err) = check(&case);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("warning: fluid.threads = 1000 is more than the"),
        "{err}"
    );
}

/// A solid program that fails during start-up, printing its error and a Rust backtrace
/// (`RUST_BACKTRACE=1`): the launcher names it with its error line (no backtrace frames) and
/// stops the fluid, still setting up, at once rather than after the stop grace.
#[test]
fn a_solver_dying_at_start_up_is_named_by_its_error_and_the_other_stopped_at_once() {
    let case = Case::new("startup-death", 20, &[], &["--startup-ms", "30000"], "");
    case.solid_script(
        "broken-solid.sh",
        &format!(
            "#!/bin/sh\n[ \"$1\" = check ] && exec {:?} \"$@\"\n\
             echo 'Error: cannot read the image stack fibres/'\necho\n\
         echo 'Caused by:'\necho '    No such file or directory (os error 2)'\necho\n\
         echo 'Stack backtrace:'\necho '   0: anyhow::error::msg'\n\
         echo '             at /rustc/abc/library/core/src/error.rs:83:36'\n\
         echo '   1: solid_solver::main'\nexit 1\n",
            env!("CARGO_BIN_EXE_fake-solid")
        ),
    );
    let (code, took, out, err) = case.timed_run();
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(
        err.contains("broken-solid.sh")
            && err.contains("exited with status 1")
            && err.contains("Error: cannot read the image stack fibres/")
            && err.contains("No such file or directory"),
        "{err}"
    );
    assert!(
        !err.contains("Stack backtrace") && !err.contains("anyhow::error::msg"),
        "{err}"
    );
    assert!(took < Duration::from_secs(3), "the launcher took {took:?}");
    assert!(
        err.contains("stopped the fluid (") && err.contains("killed by signal 9"),
        "{err}"
    );
    let pids = solver_pids(&out);
    assert_eq!(pids.len(), 2, "{out}");
    for pid in pids {
        wait_gone(pid, Duration::from_millis(500));
    }
}

/// SIGTERM is named as such (exit 143; Ctrl-C's SIGINT gives 130), and both solvers stop
/// cleanly with status 0.
#[test]
fn sigterm_is_named_and_both_solvers_stop_cleanly() {
    let case = Case::new("sigterm", 100000, &["--work-ms", "2"], &[], "");
    let child = case.start();
    case.wait_for("fake-solid-0001.txt");
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let o = child.wait_with_output().unwrap();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(143), "{out}{err}");
    assert!(err.contains("interrupted by SIGTERM at step "), "{err}");
    assert!(
        err.contains("stopped the solid (") && err.contains("stopped the fluid ("),
        "{err}"
    );
    assert_eq!(err.matches("exited with status 0").count(), 2, "{err}");
    assert!(run_files(run_id(&out)).is_empty());
}
