//! The `skinfit` binary end to end on the samples shipped in the repository.

mod common;

use common::{glb_chunks, report, s, samples, skinfit};

#[test]
fn compresses_the_sample_and_reports_the_written_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bone.glb");
    let json = dir.path().join("bone.json");
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--bones",
        "10",
        "--report",
        s(&json),
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep = report(&json);
    assert_eq!(rep["vertices"], 754);
    assert_eq!(rep["frames"], 100);
    assert_eq!(rep["bones"], 10);
    assert_eq!(rep["bandwidth"]["mesh_floats_per_frame"], 3 * 754);
    assert_eq!(rep["bandwidth"]["skin_floats_per_frame"], 120);
    // a 10-bone fit of this sample is good to a few thousandths of the model's size
    let erms_diag = rep["error"]["erms_diag"].as_f64().unwrap();
    assert!(erms_diag > 0.0 && erms_diag < 5.0, "erms_diag {erms_diag}");
    // the file is much smaller than the vertex animation it replaces
    assert!(rep["bytes"]["output"].as_u64().unwrap() < rep["bytes"]["input"].as_u64().unwrap() / 4);
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
}

#[test]
fn output_is_identical_for_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let (a, b) = (dir.path().join("a.glb"), dir.path().join("b.glb"));
    for (out, threads) in [(&a, "1"), (&b, "2")] {
        let r = skinfit(&[
            "compress",
            s(&input),
            s(out),
            "--bones",
            "6",
            "--seed",
            "7",
            "-j",
            threads,
            "-q",
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    assert!(
        std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
        "outputs differ between 1 and 2 threads"
    );
}

#[test]
fn given_bones_finds_the_true_rig_again() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rs.glb");
    let json = dir.path().join("rs.json");
    let input = samples().join("RiggedSimple/RiggedSimple.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--init",
        "given-bones",
        "--report",
        s(&json),
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let e = report(&json)["error"]["erms_diag"].as_f64().unwrap();
    assert!(e < 0.05, "erms_diag {e}");
}

#[test]
fn bad_options_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let out = dir.path().join("o.glb");
    for args in [
        vec!["--bones", "0"],
        vec!["--bones", "100000"],
        vec!["--max-influences", "0"],
        vec!["--max-influences", "9"],
        vec!["--bones", "3", "--max-influences", "4"],
        vec!["--tolerance", "0"],
        vec!["--fps", "-1"],
        vec!["--init", "given-bones"],
    ] {
        let mut all = vec!["compress", s(&input), s(&out)];
        all.extend(args.iter().copied());
        let r = skinfit(&all);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote an output");
    }
}

/// A value outside an option's stated range is refused before anything is read, in one line
/// that names the flag as typed and the range; a rig the input lacks is named by `--init`.
#[test]
fn out_of_range_values_are_refused_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let out = dir.path().join("o.glb");
    for (args, says) in [
        (
            vec!["--basis-tolerance", "2"],
            "invalid value '2' for '--basis-tolerance <BASIS_TOLERANCE>': must be a number between 0 and 1 (0 < x < 1)",
        ),
        (vec!["--reduced-tolerance", "1"], "'--reduced-tolerance <REDUCED_TOLERANCE>': must be a number between 0 and 1"),
        (vec!["--ftol", "1"], "'--ftol <FTOL>': must be a number between 0 and 1"),
        (vec!["--patience", "0"], "'--patience <PATIENCE>': must be at least 1"),
        (vec!["--relocations", "17"], "'--relocations <RELOCATIONS>': 17 is not in 0..=16"),
        (vec!["--max-memory", "0"], "'--max-memory <MIB>': must be at least 1"),
        (
            vec!["--bones", "800"],
            "invalid option --bones: 800 bones for 754 vertices: at most one bone per vertex",
        ),
        (
            vec!["--init", "given-bones"],
            "dembones-bone.glb: --init given-bones needs a skinned input; this animation has no skin",
        ),
    ] {
        let mut all = vec!["compress", s(&input), s(&out)];
        all.extend(args.iter().copied());
        let r = skinfit(&all);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote an output");
    }
}

#[test]
fn existing_output_is_kept_without_force_and_input_is_never_written() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.glb");
    std::fs::copy(samples().join("dembones-bone.glb"), &input).unwrap();
    let before = std::fs::read(&input).unwrap();
    let out = dir.path().join("out.glb");
    std::fs::write(&out, b"keep me").unwrap();
    let r = skinfit(&["compress", s(&input), s(&out), "--bones", "4", "-q"]);
    assert_eq!(r.status.code(), Some(2));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&input),
        "--bones",
        "4",
        "-q",
        "--force",
    ]);
    assert_eq!(
        r.status.code(),
        Some(2),
        "writing over the input must be refused"
    );
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--bones",
        "4",
        "-q",
        "--force",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_ne!(std::fs::read(&out).unwrap(), b"keep me");
    assert_eq!(std::fs::read(&input).unwrap(), before);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(".skinfit-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

#[test]
fn missing_input_and_missing_output_dir_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let r = skinfit(&[
        "compress",
        s(&dir.path().join("nope.glb")),
        s(&dir.path().join("o.glb")),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&dir.path().join("no/such/dir/o.glb")),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("does not exist"));
}

#[test]
fn failed_run_still_writes_a_json_error_record() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let r = skinfit(&[
        "compress",
        s(&dir.path().join("nope.glb")),
        s(&dir.path().join("o.glb")),
        "--report",
        s(&json),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let rep = report(&json);
    assert_eq!(rep["status"], "error");
    assert_eq!(rep["exit_code"], 2);
    assert!(rep["message"].as_str().unwrap().contains("nope.glb"));
}

#[test]
fn bake_and_inspect_run_on_the_samples() {
    let dir = tempfile::tempdir().unwrap();
    let pc2 = dir.path().join("bone.pc2");
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&["bake", s(&input), s(&pc2)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // 32-byte header + 100 frames × 754 vertices × 3 floats
    assert_eq!(std::fs::metadata(&pc2).unwrap().len(), 32 + 100 * 754 * 12);
    let r = skinfit(&["inspect", s(&input)]);
    assert!(r.status.success());
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(text.contains("754 vertices"), "{text}");
}

/// `-v` names the default's stages as they end: the pruning start's clustering and each of its
/// rounds with the bone count falling to B, every trade tried (the last one tried is the one
/// not kept, unless all three were), and the carry-over from its sample; without `-v` none of
/// it is printed.
#[test]
fn verbose_names_the_stages() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.glb");
    let input = samples().join("dembones-bone.glb");
    let run = |verbose: bool| {
        let mut args = vec!["compress", s(&input), s(&out), "--bones", "6", "--force"];
        if verbose {
            args.push("-v");
        }
        let r = skinfit(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        String::from_utf8_lossy(&r.stderr).into_owned()
    };
    let stderr = run(true);
    let stage = |what: &str| stderr.lines().filter(|l| l.contains(what)).count();
    assert_eq!(stage("pruning start: 8 bones clustered"), 1, "{stderr}");
    assert!(stage("pruning: ") >= 1, "{stderr}");
    let rounds: Vec<&str> = stderr.lines().filter(|l| l.contains("pruning: ")).collect();
    assert!(rounds[0].contains("pruning: 8 → 7 bones"), "{stderr}");
    assert!(rounds
        .iter()
        .all(|l| l.contains(" → 6 bones") || l.contains(" → 7 bones")));
    let trades: Vec<&str> = stderr.lines().filter(|l| l.contains("trade ")).collect();
    assert!(!trades.is_empty() && trades.len() <= 3, "{stderr}");
    let kept = trades.iter().filter(|l| l.ends_with(", kept")).count();
    assert!(kept == trades.len() || kept + 1 == trades.len(), "{stderr}");
    assert_eq!(stage("pruning start: carried over to"), 1, "{stderr}");
    let quiet = run(false);
    assert!(!quiet.contains("pruning"), "{quiet}");
}

/// `-v` prints every L-BFGS iteration with f, the relative decrease of the stopping test and
/// the ERMS, and the JSON history carries the same numbers: f never increases over an
/// L-BFGS step, and the decrease of each step is the one of its f values. The report says
/// what stopped the solver.
#[test]
fn verbose_lbfgs_progress_says_f_and_the_decrease() {
    let dir = tempfile::tempdir().unwrap();
    let (out, json) = (dir.path().join("o.glb"), dir.path().join("o.json"));
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--bones",
        "6",
        "--method",
        "lbfgs",
        "--lbfgs-iterations",
        "20",
        "--report",
        s(&json),
        "-v",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("lbfgs iteration") && l.contains(" f "))
        .collect();
    assert!(lines.len() >= 10, "{stderr}");
    assert!(lines
        .iter()
        .all(|l| l.contains("decrease") && l.contains("ERMS")));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let steps: Vec<(f64, f64)> = report["history"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|h| Some((h["objective"].as_f64()?, h["decrease"].as_f64()?)))
        .collect();
    assert!(steps.len() >= 10);
    // consecutive steps of one round: the decrease is the one of their f values, and f fell
    // (a new round starts from a new f, so not every pair matches)
    let mut matched = 0;
    for pair in steps.windows(2) {
        let ((f0, _), (f1, d1)) = (pair[0], pair[1]);
        if ((f0 - f1) / f0.abs().max(f1.abs()).max(1.0) - d1).abs() <= 1e-12 {
            assert!(f1 < f0, "f rose: {f0} → {f1}");
            matched += 1;
        }
    }
    assert!(
        matched * 2 >= steps.len(),
        "{matched} of {} steps",
        steps.len()
    );
    // 20 iterations cannot meet ftol 1e-9: the report and the summary say the cap ended it
    let stopped = &report["groups"][0]["stopped"];
    assert_eq!(stopped[0]["phase"], "lbfgs");
    assert_eq!(stopped[0]["by"], "iteration cap");
    assert_eq!(stopped[0]["iterations"], 20);
    let summary = String::from_utf8_lossy(&r.stdout);
    assert!(summary.contains("lbfgs: iteration cap (20)"), "{summary}");
}

#[test]
fn skeleton_writes_a_rig_with_rotation_tracks_below_one_root() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig.glb");
    let json = dir.path().join("rig.json");
    let html = dir.path().join("rig.html");
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--bones",
        "6",
        "--skeleton",
        "--skeleton-iterations",
        "20",
        "--skeleton-lbfgs-iterations",
        "30",
        "--report",
        s(&json),
        "--report-html",
        s(&html),
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep = report(&json);
    let sk = &rep["groups"][0]["skeleton"];
    let parents = sk["parents"].as_array().unwrap();
    assert_eq!(parents.len(), 6);
    assert_eq!(parents.iter().filter(|p| p.is_null()).count(), 1);
    // the race of the two starts, the alternation, then L-BFGS on the rig
    let phases: Vec<&str> = rep["groups"][0]["stopped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["phase"].as_str().unwrap())
        .collect();
    assert!(
        phases.ends_with(&["skeleton-start", "skeleton", "skeleton-lbfgs"]),
        "{phases:?}"
    );
    // the HTML report shows the tree: a row per joint with its parent and bone length
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("<h2>Skeleton of"), "no skeleton section");
    for (b, p) in parents.iter().enumerate() {
        let row = match p.as_u64() {
            Some(p) => format!(
                "<td class=\"n\">{b}</td><td class=\"n\">{p}</td><td class=\"n\">{:.4}</td>",
                sk["bone_lengths"][b].as_f64().unwrap()
            ),
            None => format!("<td class=\"n\">{b}</td><td class=\"n\">–</td><td class=\"n\">–</td>"),
        };
        assert!(page.contains(&row), "no row {row}");
    }
    assert_eq!(rep["bandwidth"]["skin_floats_per_frame"], 7 + 4 * 5);
    // the file plays the constrained model: its error is the fit's, up to f32 rounding
    let (written, fitted) = (
        rep["error"]["erms_diag"].as_f64().unwrap(),
        rep["fit_error"]["erms_diag"].as_f64().unwrap(),
    );
    assert!(
        (written - fitted).abs() < 0.01 * fitted,
        "{written} vs {fitted}"
    );
    assert!(written < 10.0, "erms_diag {written}");
    // the nodes: the skin's joints in the reported tree, one translation track (the root)
    let (doc, _) = glb_chunks(&std::fs::read(&out).unwrap());
    let joints: Vec<u64> = doc["skins"][0]["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_u64().unwrap())
        .collect();
    for (b, p) in parents.iter().enumerate() {
        if let Some(p) = p.as_u64() {
            let children = doc["nodes"][joints[p as usize] as usize]["children"].clone();
            assert!(
                children.as_array().unwrap().contains(&joints[b].into()),
                "joint {b} is not a child of joint {p}"
            );
        }
    }
    let moved: Vec<u64> = doc["animations"][0]["channels"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["target"]["path"] == "translation")
        .map(|c| c["target"]["node"].as_u64().unwrap())
        .collect();
    let root = sk["root"].as_u64().unwrap() as usize;
    assert_eq!(moved, vec![joints[root]]);
    let text = skinfit(&["inspect", s(&out)]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("a tree with 1 root"), "{text}");
    assert!(
        text.contains("1 of 6 joints have a translation track"),
        "{text}"
    );
}

#[test]
fn skeleton_with_affine_bones_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig.glb");
    let input = samples().join("dembones-bone.glb");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--skeleton",
        "--bone-model",
        "affine",
        "-q",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--skeleton needs rigid bones"));
    assert!(!out.exists());
}
