//! The command line of `world-server` and `coordinator train`: rules, determinism, bad input.

use integration_tests::{fixture, run, Scratch};

#[test]
fn legal_moves_of_the_fixtures() {
    // Each fixture has its expected output beside it (`NAME.moves`), derived by hand from
    // the rules of model.md section 2.
    let dir = integration_tests::repo_root().join("tests/fixtures/moves");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).expect("fixtures/moves exists") {
        let path = entry.expect("dir entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("txt") {
            continue;
        }
        let want = std::fs::read_to_string(path.with_extension("moves"))
            .expect("expected output beside fixture");
        let got = run(
            "world-server",
            &["legal-moves", path.to_str().expect("utf-8 path")],
        )
        .ok()
        .stdout();
        assert_eq!(got, want, "legal moves of {}", path.display());
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} fixtures");
}

#[test]
fn legal_moves_refuses_bad_lattices() {
    let s = Scratch::new("badlat");
    let cases = [
        ("chars.txt", "###\n#?#\n", "chars.txt:2:2"),
        ("empty.txt", "\n\n", "no modules"),
        ("apart.txt", "##..##\n", "not face-connected"),
        ("diagonal.txt", "#.\n.#\n", "not face-connected"),
    ];
    for (name, text, needle) in cases {
        let p = s.join(name);
        std::fs::write(&p, text).expect("write fixture");
        run("world-server", &["legal-moves", p.to_str().expect("utf-8")])
            .fails()
            .stderr_has(needle);
    }
    run("world-server", &["legal-moves", "/nonexistent/robot.txt"])
        .fails()
        .stderr_has("/nonexistent/robot.txt");
}

#[test]
fn train_is_deterministic_and_writes_its_files() {
    let s = Scratch::new("det");
    let args = |out: &str| {
        vec![
            "train".to_string(),
            "--modules".into(),
            "6".into(),
            "--episodes".into(),
            "60".into(),
            "--seed".into(),
            "42".into(),
            "--out".into(),
            s.join(out).display().to_string(),
        ]
    };
    let a: Vec<String> = args("a");
    let b: Vec<String> = args("b");
    run(
        "coordinator",
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .ok();
    run(
        "coordinator",
        &b.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .ok();
    let ca = std::fs::read(s.join("a/curve.csv")).expect("curve a");
    let cb = std::fs::read(s.join("b/curve.csv")).expect("curve b");
    assert_eq!(ca, cb, "same seed, same curve.csv");
    let text = String::from_utf8(ca).expect("utf-8");
    assert!(text.starts_with("episode,modules,reward,moves,failed,event\n"));
    assert_eq!(text.lines().count(), 61);
    for f in ["policy.bin", "run.toml", "timings.csv"] {
        assert!(s.join(&format!("a/{f}")).exists(), "{f} written");
    }
    // run.toml reruns the same run.
    let cfg = s.join("a/run.toml").display().to_string();
    let c = s.join("c").display().to_string();
    run("coordinator", &["train", "--config", &cfg, "--out", &c]).ok();
    assert_eq!(
        std::fs::read(s.join("c/curve.csv")).expect("curve c"),
        text.as_bytes()
    );
    // Another seed, another curve.
    let d = s.join("d").display().to_string();
    run(
        "coordinator",
        &[
            "train",
            "--modules",
            "6",
            "--episodes",
            "60",
            "--seed",
            "43",
            "--out",
            &d,
        ],
    )
    .ok();
    assert_ne!(
        std::fs::read(s.join("d/curve.csv")).expect("curve d"),
        text.as_bytes()
    );
}

#[test]
fn train_refuses_bad_input() {
    let s = Scratch::new("badin");
    let out = s.join("out").display().to_string();
    // A disconnected robot.
    let lat = s.join("apart.txt");
    std::fs::write(&lat, "#.#\n").expect("write");
    run(
        "coordinator",
        &[
            "train",
            "--lattice",
            lat.to_str().expect("utf-8"),
            "--out",
            &out,
        ],
    )
    .fails()
    .stderr_has("not face-connected");
    // A configuration with an unknown field and one out of range.
    let cfg = s.join("bad.toml");
    let good = shared::config::RunConfig::default().to_toml();
    std::fs::write(&cfg, format!("{good}\nfoo = 1\n")).expect("write");
    run(
        "coordinator",
        &[
            "train",
            "--config",
            cfg.to_str().expect("utf-8"),
            "--out",
            &out,
        ],
    )
    .fails()
    .stderr_has("foo");
    std::fs::write(&cfg, good.replace("steps = 50", "steps = 0")).expect("write");
    run(
        "coordinator",
        &[
            "train",
            "--config",
            cfg.to_str().expect("utf-8"),
            "--out",
            &out,
        ],
    )
    .fails()
    .stderr_has("steps");
    run("coordinator", &["train", "--modules", "0", "--out", &out])
        .fails()
        .stderr_has("robot.modules");
    run(
        "coordinator",
        &["train", "--alpha", "banana", "--out", &out],
    )
    .fails();
}

#[test]
fn damaged_policy_files_are_refused() {
    let s = Scratch::new("pol");
    let out = s.join("run").display().to_string();
    run(
        "coordinator",
        &["train", "--modules", "4", "--episodes", "5", "--out", &out],
    )
    .ok();
    let bytes = std::fs::read(s.join("run/policy.bin")).expect("policy written");
    let file =
        shared::policy_file::PolicyFile::from_bytes(&bytes, "policy.bin").expect("a valid policy");
    assert_eq!(file.params.len(), 2304);
    let mut bad = bytes.clone();
    bad[30] ^= 0xFF;
    let e = shared::policy_file::PolicyFile::from_bytes(&bad, "policy.bin").expect_err("damaged");
    assert!(e.to_string().contains("policy.bin"), "{e}");
    let _ = fixture("rect3x2.txt");
}

#[test]
fn every_command_has_help() {
    for (bin, sub) in [
        ("coordinator", vec!["--help"]),
        ("coordinator", vec!["train", "--help"]),
        ("world-server", vec!["--help"]),
        ("world-server", vec!["legal-moves", "--help"]),
    ] {
        let r = run(bin, &sub).ok();
        assert!(r.stdout().contains("Usage"), "{bin} {sub:?}");
    }
}
