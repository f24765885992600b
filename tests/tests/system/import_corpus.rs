//! `guqin import` against real MusicXML files written by notation programs (Finale, Sibelius,
//! MuseScore, music21, Noteflight), from the corpus the PyPI package music21 ships, and variants
//! derived from them: each either imports with a report that matches music21's reading note for
//! note, or is refused with exit status 2 and a message naming what and where.
//! tests/corpus/musicxml/ lists the files; tests/python/musicxml_corpus.py does the work.

use std::path::Path;
use std::process::Command;

use system_tests::{bin_dir, python_with_music21, tempdir};

#[test]
fn real_musicxml_files_import_as_music21_reads_them_or_are_refused_with_a_reason() {
    let out = tempdir("import-corpus");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/musicxml_corpus.py");
    let o = Command::new(python_with_music21())
        .arg(&script)
        .arg("--guqin")
        .arg(bin_dir().join("guqin"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    println!("{stdout}");
    assert!(o.status.success(), "{} failed ({}):\n{stdout}\n{stderr}", script.display(), o.status);
}
