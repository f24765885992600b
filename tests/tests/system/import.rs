//! `guqin import` as an operator runs it: a folder with a tuning table, the example piece through
//! check and plan, and every bad input a one-line error naming the file, with exit status 2.

use std::path::Path;
use std::time::Duration;

use guqin_core::score::load_score;
use system_tests::{run, scores, tempdir};

fn guqin(args: &[&str]) -> (i32, String, String) {
    let (o, _) = run("guqin", args, Duration::from_secs(60));
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A one-part MusicXML melody of quarter notes given as (step, octave).
fn melody(notes: &[(&str, u8)]) -> String {
    let body: String = notes
        .iter()
        .map(|(step, octave)| {
            format!("<note><pitch><step>{step}</step><octave>{octave}</octave></pitch><duration>1</duration></note>")
        })
        .collect();
    format!(
        "<score-partwise version=\"3.0\"><part-list><score-part id=\"P1\"/></part-list><part id=\"P1\">\
         <measure number=\"1\"><attributes><divisions>1</divisions></attributes>{body}</measure></part></score-partwise>"
    )
}

#[test]
fn a_folder_imports_with_its_tuning_table_and_the_scores_check() {
    let dir = tempdir("import-folder");
    let (inp, out) = (dir.join("in"), dir.join("out"));
    std::fs::create_dir_all(&inp).unwrap();
    // Degrees 3 5 6 of each piece's key: in 1=C manjiao E G A are the open strings 3, 4, 5; in
    // 1=F zheng diao A C D are strings 5, 6, 7.
    std::fs::write(inp.join("liu_1.xml"), melody(&[("E", 4), ("G", 4), ("A", 4)])).unwrap();
    std::fs::write(inp.join("liu_2.musicxml"), melody(&[("E", 4), ("G", 4)])).unwrap();
    std::fs::write(inp.join("shan.xml"), melody(&[("E", 4), ("G", 4), ("A", 4)])).unwrap();
    std::fs::write(inp.join("notes.txt"), "not a score").unwrap();
    let table = dir.join("tunings.csv");
    std::fs::write(&table, "piece,tuning\nliu,1=C 慢三弦定弦\nshan,1=F 正调定弦\n").unwrap();
    let (code, stdout, stderr) = guqin(&[
        "import",
        inp.to_str().unwrap(),
        "--tuning-table",
        table.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(stdout.lines().count(), 3, "{stdout}");
    let strings = |f: &str| -> Vec<(u8, &'static str)> {
        let s = load_score(&out.join(f)).unwrap();
        s.events.iter().map(|e| (e.string.number(), e.articulation.mode_name())).collect()
    };
    assert_eq!(strings("liu_1.toml"), vec![(3, "open"), (4, "open"), (5, "open")]);
    assert_eq!(strings("liu_2.toml"), vec![(3, "open"), (4, "open")]);
    assert_eq!(strings("shan.toml"), vec![(5, "open"), (6, "open"), (7, "open")]);
    let (code, _, stderr) = guqin(&["check", out.join("liu_1.toml").to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn the_example_piece_imports_checks_and_plans_its_chord_as_one_stroke() {
    let out = tempdir("import-example").join("example.toml");
    let example = scores().join("musicxml/import-example.musicxml");
    let (code, stdout, stderr) =
        guqin(&["import", example.to_str().unwrap(), "--tuning", "1=F 正调定弦", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("16 events (1 chords, 3 harmonics"), "{stdout}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("[[event]] # measure 3, beat 1: C4 with C3, sounding F3 with F2"), "{text}");
    let (code, _, stderr) = guqin(&["check", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    // The chord (event 8) is one stroke of two fingers: its second string on a row of its own.
    let (code, stdout, stderr) = guqin(&["plan", out.to_str().unwrap(), "--auto-kappa"]);
    assert_eq!(code, 0, "{stderr}");
    let chord = stdout.lines().skip_while(|l| !l.trim_start().starts_with("8 ")).nth(1).unwrap_or_default();
    assert!(chord.trim_start().starts_with("+      3 open"), "{stdout}");
    assert!(stdout.contains("no collision; within position, velocity, acceleration limits"), "{stdout}");
}

#[test]
fn bad_inputs_are_one_line_naming_the_file_with_exit_2() {
    let dir = tempdir("import-bad");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let chord_on_one_string = melody(&[("C", 2)]).replace(
        "</note></measure>",
        "</note><note><chord/><pitch><step>C</step><alter>1</alter><octave>2</octave></pitch><duration>1</duration></note></measure>",
    );
    let cases: Vec<(std::path::PathBuf, Vec<&str>, &str)> = vec![
        (write("a.xml", "this is not < xml"), vec![], "not XML"),
        (write("b.xml", "<html><body/></html>"), vec![], "not MusicXML: the document is <html>"),
        (
            write(
                "c.xml",
                &melody(&[]).replace("</attributes>", "</attributes><note><rest/><duration>4</duration></note>"),
            ),
            vec![],
            "the score has no notes",
        ),
        (write("d.xml", &melody(&[("C", 3)])), vec!["--tuning", "huang-zhong"], "unknown tuning \"huang-zhong\""),
        (
            write("e.xml", &melody(&[("C", 3), ("C", 1)])),
            vec!["--octave", "0", "--strict"],
            "measure 1, beat 2: C1 (sounding 32.70 Hz) has no position",
        ),
        (
            write("f.xml", &chord_on_one_string),
            vec!["--octave", "0", "--strict"],
            "measure 1, beat 1: a chord of two notes on one string: only string 1 sounds C#2 and C2: C2 left out",
        ),
    ];
    for (file, extra, expected) in cases {
        let mut args = vec!["import", file.to_str().unwrap(), "--out", dir.to_str().unwrap()];
        args.extend(extra);
        let (code, _, stderr) = guqin(&args);
        assert_eq!(code, 2, "{}: {stderr}", file.display());
        assert_eq!(stderr.lines().count(), 1, "{}: {stderr}", file.display());
        let line = stderr.lines().last().unwrap_or_default();
        assert!(line.contains(expected), "{}: {stderr}", file.display());
        let names_file = line.starts_with(&file.display().to_string()) || expected.starts_with("unknown tuning");
        assert!(names_file, "{stderr}");
        assert!(!Path::new(&file.with_extension("toml")).exists(), "nothing written for a refused file");
    }
}

#[test]
fn notes_that_cannot_be_played_are_left_out_each_named_in_the_output_and_the_report() {
    let dir = tempdir("import-left-out");
    let file = dir.join("low.xml");
    std::fs::write(&file, melody(&[("C", 3), ("C", 1), ("D", 3)])).unwrap();
    let report = dir.join("low.json");
    let args = ["import", file.to_str().unwrap(), "--octave", "0", "--report", report.to_str().unwrap()];
    let (code, stdout, stderr) = guqin(&args);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("2 events") && stdout.contains("1 notes left out"), "{stdout}");
    assert!(
        stdout.contains("  left out: measure 1, beat 2: C1 (sounding 32.70 Hz) has no position on the instrument"),
        "{stdout}"
    );
    assert_eq!(load_score(&file.with_extension("toml")).unwrap().events.len(), 2);
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let fates: Vec<(String, f64, Option<u64>, bool)> = r["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["spelled"].as_str().unwrap().into(),
                n["onset"].as_f64().unwrap(),
                n["event"].as_u64(),
                n["left_out"].is_string(),
            )
        })
        .collect();
    let want = [("C3", 0.0, Some(1), false), ("C1", 1.0, None, true), ("D3", 2.0, Some(2), false)];
    assert_eq!(fates, want.map(|(s, o, e, l)| (s.to_string(), o, e, l)), "{r}");
}

#[test]
fn a_chord_the_hand_cannot_span_is_refused_by_the_planner_in_one_line_with_exit_2() {
    let score = tempdir("wide-chord").join("wide.toml");
    std::fs::write(
        &score,
        "[[event]]\nstring = 1\nioi = 1.0\nfinger = \"middle\"\nwith = { string = 7, mode = \"open\" }\n",
    )
    .unwrap();
    let (code, _, stderr) = guqin(&["plan", score.to_str().unwrap(), "--auto-kappa"]);
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr
            .contains("wide.toml: event 1: a chord on strings 1 and 7, 82 mm apart at the pluck point: no two fingers"),
        "{stderr}"
    );
}
