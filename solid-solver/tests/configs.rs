//! The case files: the four solid cases build, every bad `configs/tests/solid-*.toml` is refused
//! with the message written on its first line (`# expect: ...`).

use solid_solver::Solid;
use solid_solver::schema::SolidCase;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
}

/// Loads and sets up a case; the error text of whichever stage fails.
fn setup(path: &Path) -> Result<Solid, String> {
    let case = SolidCase::load(path).map_err(|e| e.to_string())?;
    let sec = case.solid.as_ref().ok_or("no [solid]")?;
    let base = if path.is_dir() {
        path.to_path_buf()
    } else {
        path.parent().unwrap().to_path_buf()
    };
    Solid::with_base(sec, &base).map_err(|e| e.to_string())
}

#[test]
fn solid_cases_build() {
    for name in ["bar-wave", "block-tension", "notched-plate", "fibre-block"] {
        let s = setup(&root().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(s.len() > 1000, "{name}: {} particles", s.len());
        assert!(s.stable_dt() < s.dt_limit());
    }
}

#[test]
fn fibre_block_reaches_its_solid_fraction() {
    let s = setup(&root().join("fibre-block")).unwrap();
    // 0.2 x 0.1 x 0.06 box at Δs = 4.12e-3: 49 x 25 x 15 sites, target fraction 0.3.
    let sites = 49.0 * 25.0 * 15.0;
    let frac = s.len() as f64 / sites;
    assert!((frac - 0.3).abs() < 0.02, "solid fraction {frac}");
}

/// SPEC section 4's block, generated: its particle count within 2 % of the thesis's 122,868
/// (the tomography stack), fibres 3 spacings thick, in runs of a few particles.
#[test]
fn thesis_block_has_the_thesis_particle_count() {
    let s = setup(&root().join("thesis-ablator")).unwrap();
    let n = s.len() as f64;
    assert!((n / 122_868.0 - 1.0).abs() < 0.02, "{n} particles");
    // The box 0.989 x 0.489 x 0.25 at 4.12e-3: 240 x 119 x 61 sites, target fraction 0.071.
    let frac = n / (240.0 * 119.0 * 61.0);
    assert!((frac - 0.071).abs() < 0.003, "solid fraction {frac}");
}

/// `launcher check`'s memory figure for the thesis block follows its solid fraction: about the
/// 612 MB (VmHWM, 2026-12-24) the solid peaked at in a coupled run (README), not the 2.05 GiB
/// of a box full of particles, which a box of the same bounds still gets.
#[test]
fn the_memory_estimate_follows_the_fibres_solid_fraction() {
    let case = SolidCase::load(root().join("thesis-ablator")).unwrap();
    let mut sec = case.solid.unwrap();
    let fibres = solid_solver::schema::solid_facts(&sec, 0).memory_bytes;
    assert!((0.4e9..0.75e9).contains(&fibres), "{fibres:e} bytes");
    sec.geometry = vec![solid_solver::schema::Shape::Box {
        min: [0.0055, 0.0055, 0.0],
        max: [0.9945, 0.4945, 0.25],
        op: solid_solver::schema::ShapeOp::Add,
    }];
    let full = solid_solver::schema::solid_facts(&sec, 0).memory_bytes;
    assert!(full > 4.0 * fibres, "{full:e} against {fibres:e}");
}

#[test]
fn bad_solid_configs_are_refused_with_their_message() {
    let mut n = 0;
    for entry in std::fs::read_dir(root().join("tests")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !(name.starts_with("solid-") && name.ends_with(".toml")) {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{name}: no '# expect:' line"));
        match setup(&path) {
            Ok(_) => panic!("{name}: accepted"),
            Err(e) => assert!(e.contains(expect), "{name}: message {e:?} lacks {expect:?}"),
        }
        n += 1;
    }
    assert!(n >= 8, "only {n} bad configs found");
}

/// Contact follows fracture unless the case says otherwise, and every shipped case that lets
/// bonds break has it on (the coupled tiny case and channel-fibres included).
#[test]
fn contact_is_on_where_bonds_may_break_unless_turned_off() {
    let sec = |material: &str, contact: &str| {
        let text = format!(
            "version = 1\n[solid]\nspacing = 1.0\n[[solid.geometry]]\nkind = \"box\"\n\
             min = [0.0, 0.0, 0.0]\nmax = [6.0, 5.0, 4.0]\n[solid.material]\nE = 1.0\n\
             rho = 1.0\ns0 = 0.01\n{material}\n{contact}"
        );
        let case = SolidCase::from_toml_str(&text, "contact.toml".as_ref()).unwrap();
        Solid::new(case.solid.as_ref().unwrap()).unwrap()
    };
    assert!(sec("fracture = true", "").contact_enabled());
    assert!(!sec("fracture = false", "").contact_enabled());
    assert!(!sec("fracture = true", "[solid.contact]\nenabled = false").contact_enabled());
    assert!(sec("fracture = false", "[solid.contact]\nenabled = true").contact_enabled());
    for path in [
        root().join("notched-plate"),
        root().join("fibre-block"),
        root().join("channel-fibres"),
        root().join("tests").join("coupled-tiny.toml"),
    ] {
        let case = SolidCase::load(&path).unwrap();
        let s = case.solid.as_ref().unwrap();
        assert!(
            !s.material.fracture || s.contact_on(),
            "{}: fracture without contact",
            path.display()
        );
        // print-config writes the value the switch takes, and reads back to the same.
        let text = case.to_toml_string();
        let want = format!("[solid.contact]\nenabled = {}\n", s.contact_on());
        assert!(text.contains(&want), "{}: {text}", path.display());
        let back = SolidCase::from_toml_str(&text, "printed.toml".as_ref()).unwrap();
        assert_eq!(back.solid.unwrap().contact_on(), s.contact_on());
    }
}
