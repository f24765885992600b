//! `guqin import FILE|DIR...`: MusicXML pieces made into score TOML, one file per input, with
//! positions inferred for the tuning.

use std::path::{Path, PathBuf};

use anyhow::Context;
use repertoire::{Key, Octave, Options, TuningLine, TuningTable};

use super::Refused;

#[derive(clap::Args)]
pub struct Args {
    /// MusicXML files (.xml, .musicxml, .mxl) or folders of them.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Movable-do: written C sounds this key (F, bB, F#...); overrides a tuning line's key.
    #[arg(long)]
    key: Option<String>,
    /// The tuning, as a metadata line ("1=F 正调定弦", "1=bB 紧五弦定弦", "1=F"), a name
    /// (zheng-diao, manjiao, ruibin, mangong, qiliang, 慢三弦) or seven frequencies in Hz.
    #[arg(long)]
    tuning: Option<String>,
    /// A CSV of `piece name,tuning line` rows, looked up by file stem (or the stem before `_N`).
    #[arg(long)]
    tuning_table: Option<PathBuf>,
    /// Quarter notes a minute (default: the file's tempo, else 60).
    #[arg(long)]
    bpm: Option<f64>,
    /// Octave shift of the written pitches: `auto`, or a whole number of octaves.
    #[arg(long, default_value = "auto", value_parser = octave)]
    octave: Octave,
    /// Where to write: a .toml file (one input), or a folder; default beside each input.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Leave out notes no position plays (counted) instead of refusing the piece.
    #[arg(long)]
    skip_unplayable: bool,
    /// What marks a harmonic besides <harmonic/>: `staccato` (the Guqin Dataset's convention) or `none`.
    #[arg(long, default_value = "staccato", value_parser = ["staccato", "none"])]
    harmonic_mark: String,
}

fn octave(s: &str) -> Result<Octave, String> {
    match s {
        "auto" => Ok(Octave::Auto),
        n => n.parse().map(Octave::Shift).map_err(|_| format!("`auto` or a whole number of octaves, not {n:?}")),
    }
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let refuse = |e: String| anyhow::Error::from(Refused(e));
        let line = self.tuning.as_deref().map(TuningLine::parse).transpose().map_err(|e| refuse(e.to_string()))?;
        let table =
            self.tuning_table.as_deref().map(TuningTable::load).transpose().map_err(|e| refuse(e.to_string()))?;
        let key = self.key.as_deref().map(Key::parse).transpose().map_err(|e| refuse(e.to_string()))?;
        let files = repertoire::musicxml_files(&self.files).context("listing the inputs")?;
        if files.is_empty() {
            return Err(refuse("no MusicXML files (.xml, .musicxml, .mxl) in the inputs".into()));
        }
        let single_file_out = self.out.as_ref().filter(|o| o.extension().is_some_and(|x| x == "toml"));
        if single_file_out.is_some() && files.len() > 1 {
            return Err(refuse(format!("--out names one file but there are {} inputs: name a folder", files.len())));
        }
        let mut refused = Vec::new();
        for file in &files {
            let stem = file.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            let base = Options {
                bpm: self.bpm,
                octave: self.octave,
                staccato_harmonics: self.harmonic_mark == "staccato",
                skip_unplayable: self.skip_unplayable,
                ..Options::default()
            };
            let options = repertoire::options_for(&stem, line.as_ref(), table.as_ref(), key, &base);
            match repertoire::import_file(file, &options) {
                Ok(imported) => {
                    let out = output_path(file, self.out.as_deref(), single_file_out.is_some());
                    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                    }
                    std::fs::write(&out, &imported.toml).with_context(|| format!("writing {}", out.display()))?;
                    let skipped = match imported.skipped {
                        0 => String::new(),
                        n => format!(", {n} unplayable notes left out"),
                    };
                    println!(
                        "{} -> {}: {} events ({} chords, {} harmonics, {} stopped, {} slides), octave {:+}, {:.1} s{skipped}",
                        file.display(),
                        out.display(),
                        imported.events,
                        imported.chords,
                        imported.harmonics,
                        imported.stopped,
                        imported.slides,
                        imported.octave_shift,
                        imported.seconds,
                    );
                }
                Err(e) => {
                    eprintln!("{e}");
                    refused.push(e.to_string());
                }
            }
        }
        match refused.len() {
            0 => Ok(()),
            1 => Err(refuse(refused.remove(0))),
            n => Err(refuse(format!("{n} of {} files refused (each named above)", files.len()))),
        }
    }
}

fn output_path(input: &Path, out: Option<&Path>, out_is_file: bool) -> PathBuf {
    match out {
        Some(file) if out_is_file => file.to_owned(),
        Some(dir) => dir.join(input.with_extension("toml").file_name().expect("a file name")),
        None => input.with_extension("toml"),
    }
}
