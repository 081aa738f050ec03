//! The documentation is tested like code:
//!
//! - every ```` ```console ```` block of README.md is run: each `$ skinfit …` (or
//!   `$ cargo run --release -p skinfit-cli -- …`) line runs the binary, in order, in a scratch
//!   folder holding a copy of `samples/`, and must exit 0 and print the lines below it. In
//!   those lines every figure is masked (any number matches any number: times, errors and
//!   iteration counts vary with the machine and the solver), `[..]` matches any text within a
//!   line and a line `...` any number of lines; all the other text must be the same, so a
//!   renamed flag or summary line breaks the test;
//! - every `--flag` README.md or docs/ names is a flag of `skinfit`;
//! - docs/options.md is the binary's `--help`, word for word. Regenerate it with
//!   `SKINFIT_BLESS=1 cargo test -p skinfit-cli --test docs`;
//! - README.md and docs/ hold no UTC times, load averages, branch names or commit hashes
//!   outside the provenance line of each table in docs/benchmarks.md (the lines that begin
//!   with "Measured").

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(path: &str) -> String {
    std::fs::read_to_string(repo().join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn skinfit() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skinfit"))
}

// ---- README's command blocks

/// One `$ command` of a console block and the output shown below it.
struct Example {
    line: usize,
    command: String,
    expected: Vec<String>,
}

/// The commands of README.md's ```` ```console ```` blocks.
fn console_examples(text: &str) -> Vec<Example> {
    let mut out: Vec<Example> = Vec::new();
    let mut in_console = false;
    for (i, line) in text.lines().enumerate() {
        let fence = line.trim_start();
        if fence.starts_with("```") {
            in_console = !in_console && fence.trim_start_matches('`').trim() == "console";
            continue;
        }
        if !in_console {
            continue;
        }
        if let Some(command) = line.strip_prefix("$ ") {
            out.push(Example {
                line: i + 1,
                command: command.trim().to_string(),
                expected: Vec::new(),
            });
        } else if let Some(last) = out.last_mut() {
            last.expected.push(line.trim_end().to_string());
        } else {
            panic!("README.md:{}: output before any `$ ` command", i + 1);
        }
    }
    out
}

/// The arguments of `skinfit` a documented command line runs, or None for `mkdir DIR`
/// (made by the test).
fn skinfit_args(command: &str) -> Option<Vec<String>> {
    assert!(
        !command.contains(['\'', '"', '*', '$', '|', '>', '<', ';', '&']),
        "`{command}`: the test splits command lines at spaces only"
    );
    let words: Vec<String> = command.split_whitespace().map(String::from).collect();
    let cargo_run = ["cargo", "run", "--release", "-p", "skinfit-cli", "--"];
    if words.first().map(String::as_str) == Some("mkdir") {
        return None;
    }
    if words.len() > cargo_run.len() && words[..cargo_run.len()] == cargo_run {
        return Some(words[cargo_run.len()..].to_vec());
    }
    assert_eq!(
        words.first().map(String::as_str),
        Some("skinfit"),
        "`{command}`: a console block runs skinfit, `cargo run --release -p skinfit-cli -- …` or mkdir"
    );
    Some(words[1..].to_vec())
}

/// A part of an expected line.
#[derive(Debug)]
enum Seg {
    Text(String),
    Number,
    Any,
}

/// The length of the number at the start of `s` (digits, a fraction, an exponent), 0 if none.
fn number_len(s: &str) -> usize {
    let b = s.as_bytes();
    let digits = |mut i: usize| {
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        i
    };
    let mut i = digits(0);
    if i == 0 {
        return 0;
    }
    if i + 1 < b.len() && b[i] == b'.' && b[i + 1].is_ascii_digit() {
        i = digits(i + 1);
    }
    if i + 1 < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let j = if b[i + 1] == b'-' || b[i + 1] == b'+' {
            i + 2
        } else {
            i + 1
        };
        if j < b.len() && b[j].is_ascii_digit() {
            i = digits(j);
        }
    }
    i
}

/// An expected line as text, masked numbers and `[..]`. A digit right after a letter (`pc2`,
/// `E_RMS`) is text.
fn segments(line: &str) -> Vec<Seg> {
    let mut segs = Vec::new();
    let mut text = String::new();
    let mut rest = line;
    let mut prev: Option<char> = None;
    while let Some(c) = rest.chars().next() {
        let after_word = prev.is_some_and(|p| p.is_alphanumeric() || p == '_' || p == '.');
        let n = if after_word { 0 } else { number_len(rest) };
        if let Some(r) = rest.strip_prefix("[..]") {
            segs.push(Seg::Text(std::mem::take(&mut text)));
            segs.push(Seg::Any);
            rest = r;
            prev = None;
        } else if n > 0 {
            segs.push(Seg::Text(std::mem::take(&mut text)));
            segs.push(Seg::Number);
            prev = rest[..n].chars().last();
            rest = &rest[n..];
        } else {
            text.push(c);
            prev = Some(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    segs.push(Seg::Text(text));
    segs.retain(|s| !matches!(s, Seg::Text(t) if t.is_empty()));
    segs
}

fn line_matches(segs: &[Seg], s: &str) -> bool {
    match segs.split_first() {
        None => s.is_empty(),
        Some((Seg::Text(t), rest)) => s
            .strip_prefix(t.as_str())
            .is_some_and(|r| line_matches(rest, r)),
        Some((Seg::Number, rest)) => {
            let n = number_len(s);
            n > 0 && line_matches(rest, &s[n..])
        }
        Some((Seg::Any, rest)) => s
            .char_indices()
            .map(|(i, _)| i)
            .chain([s.len()])
            .any(|i| line_matches(rest, &s[i..])),
    }
}

/// Whether `actual` is what `expected` shows (`...` matching any lines).
fn output_matches(expected: &[String], actual: &[&str]) -> bool {
    match expected.split_first() {
        None => actual.is_empty(),
        Some((e, rest)) if e == "..." => {
            (0..=actual.len()).any(|k| output_matches(rest, &actual[k..]))
        }
        Some((e, rest)) => {
            !actual.is_empty()
                && line_matches(&segments(e), actual[0].trim_end())
                && output_matches(rest, &actual[1..])
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn readme_commands_run_and_print_what_it_shows() {
    let readme = read("README.md");
    let examples = console_examples(&readme);
    assert!(
        examples.len() >= 4,
        "README.md has {} console commands",
        examples.len()
    );
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&repo().join("samples"), &dir.path().join("samples"));
    let mut failures = Vec::new();
    for ex in &examples {
        let Some(args) = skinfit_args(&ex.command) else {
            for d in ex.command.split_whitespace().skip(1) {
                std::fs::create_dir_all(dir.path().join(d)).unwrap();
            }
            continue;
        };
        let out = skinfit()
            .args(&args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let actual: Vec<&str> = text.lines().collect();
        if !out.status.success() || !output_matches(&ex.expected, &actual) {
            failures.push(format!(
                "README.md:{}: $ {}\n  exit status {:?}\n  README shows:\n    {}\n  it printed:\n    {}",
                ex.line,
                ex.command,
                out.status.code(),
                ex.expected.join("\n    "),
                actual.join("\n    ")
            ));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n\n"));
}

/// The matcher itself: figures and `[..]` are masked, nothing else.
#[test]
fn the_matcher_masks_figures_only() {
    let m = |e: &str, a: &str| line_matches(&segments(e), a);
    assert!(m(
        "  iterations, time   24, 0.13 s",
        "  iterations, time   31, 1.5 s"
    ));
    assert!(m("  max 3.1960e-2, B 16", "  max 1.0e-3, B 8"));
    assert!(m(
        "  floats a frame     2262 → 120 (18.9×)",
        "  floats a frame     2262 → 96 (23.6×)"
    ));
    assert!(!m(
        "  iterations, time   24, 0.13 s",
        "  iteration, time   24, 0.13 s"
    ));
    assert!(!m("  ERMS 0.3", "  ERMS n/a"));
    assert!(!m("out.pc2", "out.pc3"));
    assert!(m("input [..].glb", "input samples/x.glb"));
    assert!(!m("input [..].glb", "input samples/x.gltf"));
    let lines = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert!(output_matches(
        &lines(&["a", "...", "z 1"]),
        &["a", "b", "c", "z 2"]
    ));
    assert!(!output_matches(&lines(&["a", "z"]), &["a", "b", "z"]));
    assert!(!output_matches(&lines(&["a"]), &["a", "b"]));
}

// ---- flags and the options reference

/// `skinfit [COMMAND] --help` as the binary prints it.
fn help(command: &[&str]) -> String {
    let out = skinfit().args(command).arg("--help").output().unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

const COMMANDS: [&[&str]; 4] = [&[], &["compress"], &["bake"], &["inspect"]];

/// docs/options.md, as it must read: the help of every command.
fn options_reference() -> String {
    let mut doc = String::from(
        "# Options reference\n\n\
         Every command and option of `skinfit`, exactly as `skinfit --help` and\n\
         `skinfit COMMAND --help` print them (ranges, defaults and examples included). This page is\n\
         generated from the binary, and a test (`crates/skinfit-cli/tests/docs.rs`) fails when the\n\
         two differ; after changing an option, regenerate it with\n\n\
         \x20   SKINFIT_BLESS=1 cargo test -p skinfit-cli --test docs\n\n\
         How the error targets work: [error-targets.md](error-targets.md). The methods and their\n\
         options: [methods.md](methods.md).\n",
    );
    for c in COMMANDS {
        let shown = ["skinfit"]
            .iter()
            .chain(c)
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        doc.push_str(&format!(
            "\n## `{shown} --help`\n\n```text\n{}```\n",
            help(c)
        ));
    }
    doc
}

#[test]
fn options_reference_is_the_help() {
    let path = repo().join("docs/options.md");
    let want = options_reference();
    if std::env::var_os("SKINFIT_BLESS").is_some() {
        std::fs::write(&path, &want).unwrap();
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let first = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "docs/options.md differs from the binary's --help from line {} on; regenerate it with \
             SKINFIT_BLESS=1 cargo test -p skinfit-cli --test docs\n  docs:   {:?}\n  --help: {:?}",
            first + 1,
            have.lines().nth(first),
            want.lines().nth(first)
        );
    }
}

/// The long flags `text` names (`--max-error`, not `--` alone or `---`).
fn flags_in(text: &str) -> Vec<String> {
    let mut flags = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("--") {
        let before = rest[..i].chars().last();
        let after = &rest[i + 2..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        let standalone = before.is_none_or(|c| !(c.is_alphanumeric() || c == '-'));
        if standalone && name.starts_with(|c: char| c.is_ascii_lowercase()) {
            flags.push(format!("--{}", name.trim_end_matches('-')));
        }
        rest = &after[name.len()..];
    }
    flags
}

/// Flags of other programs the docs show (cargo, npm, Blender, the benchmark scripts).
const OTHER_PROGRAMS: [&str; 20] = [
    "--workspace",
    "--locked",
    "--release",
    "--path",
    "--open",
    "--doc",
    "--bench",
    "--check",
    "--all",
    "--no-audit",
    "--no-fund",
    "--silent",
    "--call-graph",
    "--all-targets",
    "--example",
    "--topology",
    "--test",
    "--factory-startup",
    "--python",
    "--match-frame0",
];

#[test]
fn every_flag_the_docs_name_is_one_of_skinfit() {
    let known: Vec<String> = COMMANDS.iter().flat_map(|c| flags_in(&help(c))).collect();
    let mut files = vec!["README.md".to_string()];
    for e in std::fs::read_dir(repo().join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") {
            files.push(format!("docs/{name}"));
        }
    }
    let mut unknown = Vec::new();
    for f in &files {
        for flag in flags_in(&read(f)) {
            let other = OTHER_PROGRAMS.contains(&flag.as_str()) || flag.starts_with("--ignored");
            if !other && !known.contains(&flag) {
                unknown.push(format!("{f}: {flag}"));
            }
        }
    }
    unknown.dedup();
    assert!(
        unknown.is_empty(),
        "flags skinfit does not have:\n{}",
        unknown.join("\n")
    );
}

/// The README's test command is the one `.ci/run` runs.
#[test]
fn readme_test_command_is_the_ci_one() {
    let command = "cargo test --workspace --release --locked";
    assert!(read("README.md").lines().any(|l| l.trim() == command));
    assert!(read(".ci/run").lines().any(|l| l.trim() == command));
}

// ---- the docs speak of the project

/// Why `line` reads like a lab notebook, if it does: a UTC time, a load average, a branch
/// name or a commit hash.
fn notebook(line: &str) -> Option<String> {
    let lower = line.to_lowercase();
    if line.contains("UTC") || time_of_day(line) {
        return Some("a UTC time".into());
    }
    for load in ["load average", "load ≈", "load about"] {
        if lower.contains(load) {
            return Some("a load average".into());
        }
    }
    let words: Vec<&str> = line
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
        .collect();
    for (i, w) in words.iter().enumerate() {
        let load = *w == "load"
            && words
                .get(i + 1)
                .is_some_and(|n| n.starts_with(|c: char| c.is_ascii_digit()));
        if load {
            return Some("a load average".into());
        }
        let branch = ["issue-", "review-"].iter().any(|p| {
            w.strip_prefix(p)
                .is_some_and(|r| r.starts_with(|c: char| c.is_ascii_digit()))
        });
        if branch {
            return Some(format!("a branch name ({w})"));
        }
        for part in w.split('-') {
            let hex = part.len() >= 7
                && part
                    .chars()
                    .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase())
                && part.chars().any(|c| c.is_ascii_digit())
                && part.chars().any(|c| c.is_ascii_alphabetic());
            if hex {
                return Some(format!("a commit hash ({part})"));
            }
        }
    }
    None
}

/// Whether `line` holds a time of day (`22:50`) or a date (`2026-12-16`).
fn time_of_day(line: &str) -> bool {
    let b = line.as_bytes();
    let digit = |i: usize| b.get(i).is_some_and(u8::is_ascii_digit);
    let edge = |i: Option<usize>| {
        i.and_then(|i| b.get(i))
            .is_none_or(|c| !(c.is_ascii_digit() || b":.".contains(c)))
    };
    (0..b.len()).any(|i| {
        let hh_mm = |h: usize| {
            b.get(i + h) == Some(&b':')
                && digit(i + h + 1)
                && digit(i + h + 2)
                && edge(i.checked_sub(1))
                && edge(Some(i + h + 3))
                && b[i] <= b'2'
                && b.get(i + h + 1).is_some_and(|&c| c <= b'5')
        };
        let date = line.get(i..i + 10).is_some_and(|d| {
            d.starts_with("20")
                && d.bytes().enumerate().all(|(k, c)| {
                    if k == 4 || k == 7 {
                        c == b'-'
                    } else {
                        c.is_ascii_digit()
                    }
                })
        });
        (digit(i) && ((digit(i + 1) && hh_mm(2)) || hh_mm(1))) || date
    })
}

#[test]
fn docs_speak_of_the_project_not_of_how_the_work_went() {
    assert!(time_of_day("4 swap rounds (22:50)") && time_of_day("on 2026-12-16"));
    assert!(!time_of_day(
        "ratio 1:2.5, 10⁸ vertex-frames, 0.15 × 12:345"
    ));
    assert!(notebook("Measured 2026-12-17 01:18 UTC").is_some());
    assert!(notebook("on main 4882aea").is_some());
    assert!(notebook("on branch issue-13-h").is_some());
    assert!(notebook("(load 1.5)").is_some());
    assert!(notebook("E_RMS 1e-3, 0.581 × Dem Bones, 10⁸ vertex-frames, deadbeef").is_none());
    let mut files = vec!["README.md".to_string()];
    for e in std::fs::read_dir(repo().join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") {
            files.push(format!("docs/{name}"));
        }
    }
    let mut found = Vec::new();
    for f in &files {
        for (i, line) in read(f).lines().enumerate() {
            if f == "docs/benchmarks.md" && line.starts_with("Measured ") {
                continue; // the provenance line of a table
            }
            if let Some(why) = notebook(line) {
                found.push(format!("{f}:{}: {why}", i + 1));
            }
        }
    }
    assert!(found.is_empty(), "\n{}", found.join("\n"));
}
