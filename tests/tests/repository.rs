//! The repository stands on its own: the README and docs/ reference nothing a clone lacks,
//! every SPEC section they and the code cite is in docs/method.md, the README names the
//! prerequisites and a measured test time, and CI runs the README's test command.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// README.md and every page of docs/.
fn pages() -> Vec<PathBuf> {
    let mut v = vec![root().join("README.md")];
    for e in std::fs::read_dir(root().join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            v.push(p);
        }
    }
    v.sort();
    v
}

/// The Rust sources of the workspace (not target/).
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_dir() {
            if name != "target" && !name.starts_with('.') {
                sources(&p, out);
            }
        } else if name.ends_with(".rs") {
            out.push(p);
        }
    }
}

/// Paths in backticks or markdown links that name a file of the repository
/// (`docs/ibm.md`, `configs/channel-fibres`, `../x`): each must exist, inside it.
fn repository_paths(text: &str) -> Vec<String> {
    const TOP: [&str; 8] = [
        "docs/",
        "configs/",
        "coupler-proto/",
        "fluid-solver/",
        "solid-solver/",
        "launcher/",
        "tests/",
        "../",
    ];
    let mut found = Vec::new();
    let mut take = |s: &str| {
        let s = s.trim_end_matches(['.', ',', ':', ')']);
        if TOP.iter().any(|t| s.starts_with(t))
            && !s.contains(['<', '>', '*', '{', '}', ' ', '|', '$'])
            && !s.contains("NNNN")
            && !s.split('/').any(|seg| seg == "output")
        {
            found.push(s.to_string());
        }
    };
    for (i, chunk) in text.split('`').enumerate() {
        if i % 2 == 1 {
            take(chunk);
        }
    }
    for part in text.split("](").skip(1) {
        if let Some(end) = part.find(')') {
            take(&part[..end]);
        }
    }
    found
}

#[test]
fn the_readme_and_docs_reference_nothing_outside_the_repository() {
    let root = root().canonicalize().unwrap();
    let mut bad = Vec::new();
    for page in pages() {
        let text = read(&page);
        for word in ["../shared", "shared/", "SPEC.md", "thesis.txt", "seed/"] {
            if text.contains(word) {
                bad.push(format!("{}: names {word:?}", page.display()));
            }
        }
        for p in repository_paths(&text) {
            // A path is relative to the page for ../ links, else to the repository root or
            // to a crate of it (a crate's page names `tests/physics.rs`). Run outputs
            // (`output/`) are not checked: a clone has none before its first run.
            let p0 = p.split('#').next().unwrap();
            let bases: Vec<PathBuf> = if p.starts_with("../") {
                vec![page.parent().unwrap().to_path_buf()]
            } else {
                [
                    "",
                    "fluid-solver",
                    "solid-solver",
                    "coupler-proto",
                    "launcher",
                    "tests",
                ]
                .iter()
                .map(|c| root.join(c))
                .collect()
            };
            match bases.iter().find_map(|b| b.join(p0).canonicalize().ok()) {
                Some(t) if t.starts_with(&root) => {}
                Some(t) => bad.push(format!(
                    "{}: {p} is outside: {}",
                    page.display(),
                    t.display()
                )),
                None => bad.push(format!("{}: {p} does not exist", page.display())),
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn every_spec_section_cited_is_in_docs_method() {
    let method = read(&root().join("docs/method.md"));
    let headings: Vec<u32> = method
        .lines()
        .filter_map(|l| l.strip_prefix("## §"))
        .filter_map(|l| l.split(' ').next()?.parse().ok())
        .collect();
    assert_eq!(headings, [1, 2, 3, 4, 5], "docs/method.md's sections");
    let mut files = pages();
    sources(&root(), &mut files);
    let mut cited = std::collections::BTreeSet::new();
    for f in &files {
        let text = read(f);
        for part in text.split("SPEC").skip(1) {
            let rest = part
                .trim_start_matches(['\'', 's'])
                .trim_start()
                .trim_start_matches("section")
                .trim_start_matches('§')
                .trim_start();
            let n: String = rest.chars().take_while(char::is_ascii_digit).collect();
            if let Ok(n) = n.parse::<u32>() {
                cited.insert((n, f.display().to_string()));
            }
        }
    }
    assert!(cited.len() > 10, "the citations are found: {cited:?}");
    let missing: Vec<_> = cited
        .iter()
        .filter(|(n, _)| !headings.contains(n))
        .collect();
    assert!(
        missing.is_empty(),
        "cited, not in docs/method.md: {missing:?}"
    );
    // The papers the method follows are named with their years.
    for paper in [
        "Costa, P. (2018)",
        "Wray, A. A. (1990)",
        "Breugem, W.-P. (2012)",
        "Uhlmann, M. (2005)",
        "Roma, A. M., Peskin, C. S. & Berger, M. J. (1999)",
        "Silling, S. A. (2000)",
        "Silling, S. A., Epton, M.",
        "Macek, R. W. & Silling, S. A. (2007)",
        "Johnson, T. A. & Patel, V. C. (1999)",
    ] {
        assert!(
            method.contains(paper),
            "docs/method.md's references: {paper}"
        );
    }
}

#[test]
fn the_readme_names_its_prerequisites_and_ci_runs_its_test_command() {
    let readme = read(&root().join("README.md"));
    let commands = readme
        .split("## The two commands")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("a section \"The two commands\"");
    assert!(
        commands.contains("Rust") && commands.contains("C linker"),
        "the prerequisites: {commands}"
    );
    // The indented lines are the commands: the run on the default case, then the tests.
    let lines: Vec<&str> = commands
        .lines()
        .filter_map(|l| l.strip_prefix("    "))
        .collect();
    assert_eq!(lines.len(), 2, "two commands: {lines:?}");
    let case = lines[0]
        .split("launcher start ")
        .nth(1)
        .expect("the run command starts the launcher on a case");
    assert!(
        root().join(case.trim()).join("case.toml").is_file(),
        "the default case {case} exists"
    );
    let ci = read(&root().join(".ci/run"));
    assert!(
        ci.lines().any(|l| l.trim() == lines[1].trim()),
        ".ci/run runs the README's test command {:?}:\n{ci}",
        lines[1]
    );
    // The test time is a measurement: minutes and seconds on a fresh clone, at a commit.
    let measured = commands.contains("on a fresh clone")
        && commands.contains(" min ")
        && commands.split_whitespace().any(|w| {
            w.len() >= 7
                && w.trim_end_matches([',', '.', ')'])
                    .chars()
                    .all(|c| c.is_ascii_hexdigit())
        });
    assert!(measured, "a measured test time: {commands}");
}
