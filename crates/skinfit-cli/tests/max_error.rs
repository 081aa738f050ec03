//! `--max-error` / `--max-distance`: the fewest bones that meet an error target, on the
//! samples shipped in the repository.

mod common;

use common::{report, s, samples, skinfit};

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn a_target_gets_the_fewest_bones_that_meet_it_in_the_written_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let (out, json) = (dir.path().join("bone.glb"), dir.path().join("bone.json"));
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--max-error",
        "0.5%",
        "--report",
        s(&json),
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rep = report(&json);
    let search = &rep["search"];
    let b = rep["bones"].as_u64().unwrap();
    assert_eq!(search["met"], true);
    assert_eq!(search["target"], "--max-error 0.5%");
    assert_eq!(search["skeletons"][0]["chosen"].as_u64(), Some(b));
    // the bound is 0.5 % of the diagonal, and the written file is within it
    let diag = f(&rep["error"]["diag"]);
    assert!((f(&search["rms_bound"]) - 0.005 * diag).abs() < 1e-12 * diag);
    assert!(f(&rep["error"]["rms"]) <= 0.005 * diag, "{}", rep["error"]);
    // the curve: bandwidth per point, a fit of the whole animation at B (exact, or grown
    // from B − 1) meets, and the exact fit at B − 1 misses
    let curve = search["skeletons"][0]["curve"].as_array().unwrap();
    for c in curve {
        let cb = c["bones"].as_u64().unwrap();
        assert_eq!(c["floats_per_frame"].as_u64(), Some(12 * cb));
        assert_eq!(c["bits_per_second"].as_u64(), Some(12 * cb * 64 * 24));
        assert!(f(&c["rms"]) > 0.0 && f(&c["max"]) >= f(&c["rms"]));
        assert!(["locate", "exact", "grown"].contains(&c["fit"].as_str().unwrap()));
    }
    let at = |bones: u64, fit: &str| {
        curve
            .iter()
            .find(|c| c["bones"].as_u64() == Some(bones) && c["fit"] == fit)
    };
    assert!(
        [at(b, "exact"), at(b, "grown")]
            .iter()
            .any(|c| c.is_some_and(|c| c["meets"] == true)),
        "{curve:?}"
    );
    assert_eq!(
        at(b - 1, "exact").map(|c| c["meets"].clone()),
        Some(false.into()),
        "{curve:?}"
    );
    // and a plain run with one bone fewer does not meet it
    let fewer = dir.path().join("fewer.json");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&dir.path().join("fewer.glb")),
        "--bones",
        &(b - 1).to_string(),
        "--report",
        s(&fewer),
        "-q",
    ]);
    assert!(r.status.success());
    assert!(f(&report(&fewer)["error"]["rms"]) > 0.005 * diag);
}

#[test]
fn an_unreachable_target_writes_the_best_file_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let (out, json) = (dir.path().join("bone.glb"), dir.path().join("bone.json"));
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "--max-distance",
        "0.1mm",
        "--max-bones",
        "2",
        "--report",
        s(&json),
        "-q",
    ]);
    assert_eq!(r.status.code(), Some(3));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("--max-distance 0.1mm not met within --max-bones 2")
            && stderr.contains("max distance"),
        "{stderr}"
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    let rep = report(&json);
    assert_eq!(rep["search"]["met"], false);
    assert!(rep["bones"].as_u64().unwrap() <= 2);
    // the message quotes the written file's error
    let max = f(&rep["error"]["max"]);
    assert!(stderr.contains(&format!("{max:.4e}")), "{stderr}");
}

#[test]
fn bad_bounds_are_refused_naming_the_value() {
    let dir = tempfile::tempdir().unwrap();
    let input = samples().join("dembones-bone.glb");
    let out = dir.path().join("o.glb");
    for (args, says) in [
        (vec!["--max-error", "5ft"], "5ft"),
        (vec!["--max-error", "0"], "`0` must be greater than 0"),
        (vec!["--max-distance", "-2mm"], "-2mm"),
        (vec!["--max-error", "1%", "--bones", "5"], "--bones"),
        (vec!["--max-error", "1%", "--max-bones", "0"], "at least 1"),
        (vec!["--max-error", "1%", "--init", "given-bones"], "--init"),
    ] {
        let mut all = vec!["compress", s(&input), s(&out)];
        all.extend(&args);
        let r = skinfit(&all);
        assert_eq!(r.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(stderr.contains(says), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} wrote an output");
    }
}

#[test]
fn each_input_gets_its_own_b_and_the_html_shows_the_curve() {
    let dir = tempfile::tempdir().unwrap();
    let a = samples().join("dembones-bone.glb");
    let b = samples().join("RiggedSimple/RiggedSimple.glb");
    let json = dir.path().join("batch.json");
    let r = skinfit(&[
        "compress",
        s(&a),
        s(&b),
        "--out-dir",
        s(dir.path()),
        "--max-error",
        "1%",
        "--report",
        s(&json),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    let reps = report(&json);
    for (line, rep) in stdout.lines().zip(reps.as_array().unwrap()) {
        assert!(line.contains(&format!(": B {},", rep["bones"])), "{line}");
        assert_eq!(rep["search"]["met"], true);
    }
    assert_eq!(stdout.lines().count(), 2, "{stdout}");

    let html = dir.path().join("bone.html");
    let r = skinfit(&[
        "compress",
        s(&a),
        s(&dir.path().join("one.glb")),
        "--max-error",
        "1%",
        "--report-html",
        s(&html),
        "-q",
    ]);
    assert!(r.status.success());
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("Error against bandwidth") && page.contains("chosen B = "));
    assert!(page.contains("RMS target") && page.contains("bit/s"));
    assert!(page.contains("front, by error") && page.contains("side, by dominant bone"));
}
