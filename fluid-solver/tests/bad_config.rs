//! Each bad case file in configs/tests/fluid-*.toml is refused with the message it must
//! produce (key, value, expectation), and the binary exits non-zero on it.

use fluid_solver::schema::FluidCase;
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/tests")
}

const CASES: &[(&str, &str)] = &[
    (
        "fluid-negative-re.toml",
        "fluid.re = -5.0: expected a finite number > 0",
    ),
    (
        "fluid-re-and-nu.toml",
        "fluid.re / nu = both given: expected exactly one of re and nu",
    ),
    (
        "fluid-cfl.toml",
        "fluid.time.cfl = 1.5: expected a number in (0, 1]",
    ),
    (
        "fluid-unpaired-periodic.toml",
        "fluid.bc.x_hi.type = \"wall\": expected \"periodic\", since x_lo is periodic",
    ),
    (
        "fluid-wall-normal-velocity.toml",
        "fluid.bc.z_lo.velocity = [0.0, 0.0, 1.0]: expected a tangential wall velocity",
    ),
    (
        "fluid-bulk-axis-not-periodic.toml",
        "fluid.drive.axis = \"z\": expected a periodic axis",
    ),
    (
        "fluid-zero-cells.toml",
        "fluid.grid.n = [0, 8, 8]: expected three cell counts in 1..=16384",
    ),
    (
        "fluid-unknown-bc-type.toml",
        "unknown variant `slip`, expected one of `periodic`",
    ),
    (
        "fluid-implicit-outflow-x.toml",
        "fluid.time.diffusion = \"implicit\": expected \"explicit\" with an outflow on x_hi (implicit diffusion takes outflows on z only)",
    ),
    ("fluid-unknown-key.toml", "unknown field `reynolds`"),
    ("fluid-unknown-bc-key.toml", "unknown field `speed`"),
];

#[test]
fn every_bad_file_gives_its_message() {
    for (file, expected) in CASES {
        let err = FluidCase::load(dir().join(file))
            .expect_err(file)
            .to_string();
        assert!(
            err.contains(expected),
            "{file}: got\n{err}\nexpected to contain\n{expected}"
        );
    }
}

#[test]
fn every_bad_file_is_listed() {
    let mut listed: Vec<&str> = CASES.iter().map(|c| c.0).collect();
    listed.sort();
    let mut found: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("fluid-") && n.ends_with(".toml"))
        .collect();
    found.sort();
    assert_eq!(listed, found);
}

#[test]
fn the_shipped_cases_are_valid() {
    for c in ["taylor-green", "poiseuille", "couette", "channel"] {
        let d = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(c);
        FluidCase::load(&d).unwrap_or_else(|e| panic!("{c}: {e}"));
    }
}

#[test]
fn the_binary_exits_non_zero_with_the_message() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fluid-solver"))
        .arg("check")
        .arg(dir().join("fluid-cfl.toml"))
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fluid.time.cfl = 1.5: expected a number in (0, 1]"),
        "{err}"
    );
}
