//! `guqin experiment repertoire`: a collection (MusicXML imported as `guqin import` imports it,
//! and score TOML) planned at the kappa each phrase needs and played in simulated time (or live
//! over Zenoh), each phrase into a run folder of its own; `repertoire.md`, `.json` and `.html`
//! over them all.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;

use guqin_core::rig::Rig;
use guqin_core::score::{Score, load_score, parse_score};
use repertoire::{Key, Options, TuningLine, TuningTable};
use run::RunFolder;
use run::repertoire::{Asks, Phrase, Played, Repertoire, Stage};
use sim::world::WorldConfig;

use crate::drivers::simulated::{SimulateOptions, simulate};
use crate::session::{PerformOptions, PlanRefused};

/// How the collection comes in: the tuning line for every file, else a piece's row of the
/// table, else zheng diao; the key and the rest of the import options.
pub struct ImportRules {
    pub line: Option<TuningLine>,
    pub table: Option<TuningTable>,
    pub key: Option<Key>,
    pub base: Options,
}

pub struct RepertoireOptions {
    /// Score TOML and MusicXML files, in the order the report lists them.
    pub files: Vec<PathBuf>,
    pub import: ImportRules,
    /// The rig, with the primitives it plays with.
    pub rig: Rig,
    /// Which primitives those are, for the report.
    pub calibration: String,
    pub world: WorldConfig,
    /// Phrases played at once.
    pub jobs: usize,
    pub out: PathBuf,
    /// Play each phrase live over Zenoh (`guqin perform`'s session on a local stack of the
    /// twin) instead of in simulated time.
    pub live: Option<Live>,
}

/// How the phrases are played live: where the node binaries are, how long each may take to
/// come up, and the operator's interrupt.
pub struct Live {
    pub bin_dir: Option<PathBuf>,
    pub node_timeout: Option<Duration>,
    pub cancel: Arc<AtomicBool>,
}

/// The repertoire's files: `repertoire.json`, `.md`, `.html`, and a run folder per phrase.
pub struct RepertoireFolder(pub PathBuf);

impl RepertoireFolder {
    pub fn json(&self) -> PathBuf {
        self.0.join("repertoire.json")
    }
    pub fn markdown(&self) -> PathBuf {
        self.0.join("repertoire.md")
    }
    pub fn html(&self) -> PathBuf {
        self.0.join("repertoire.html")
    }
    /// The run folder of the `n`th phrase (from 1), from `file`.
    fn phrase(&self, n: usize, file: &Path) -> (String, RunFolder) {
        let stem = file.file_stem().map_or_else(|| "phrase".into(), |s| s.to_string_lossy().into_owned());
        let name = format!("phrases/{n:03}-{stem}");
        (name.clone(), RunFolder::new(self.0.join(name)))
    }
}

/// Plays every phrase, `jobs` at a time, saying how far it has got; writes the report.
pub fn repertoire(opts: &RepertoireOptions) -> anyhow::Result<Repertoire> {
    let folder = RepertoireFolder(opts.out.clone());
    std::fs::create_dir_all(&opts.out)?;
    let total = opts.files.len();
    let next = AtomicUsize::new(0);
    let phrases: Mutex<Vec<Option<Phrase>>> = Mutex::new(vec![None; total]);
    // Phrases done, events played, events correct.
    let running = Mutex::new((0usize, 0usize, 0usize));
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.clamp(1, total.max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(file) = opts.files.get(i) else { break };
                    let phrase = play(opts, &folder, i + 1, file);
                    let mut r = running.lock().unwrap_or_else(|e| e.into_inner());
                    r.0 += 1;
                    let how = match (&phrase.played, &phrase.refused) {
                        (Some(p), _) => {
                            r.1 += p.events;
                            r.2 += p.correct;
                            format!("{} of {} correct", p.correct, p.events)
                        }
                        (None, Some((stage, reason))) => format!("{stage:?} refused: {reason}"),
                        (None, None) => "not played".into(),
                    };
                    let share = if r.1 == 0 { 0.0 } else { 100.0 * r.2 as f64 / r.1 as f64 };
                    eprintln!(
                        "phrase {} of {total} ({}): {how}; so far {} of {} events correct ({share:.1}%)",
                        r.0, phrase.file, r.2, r.1
                    );
                    phrases.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(phrase);
                }
            });
        }
    });
    let phrases = phrases.into_inner().unwrap_or_else(|e| e.into_inner()).into_iter().flatten().collect();
    let report = Repertoire::of(opts.world.seed, opts.calibration.clone(), phrases);
    run::records::write(&folder.json(), &report)?;
    std::fs::write(folder.markdown(), report.markdown())?;
    std::fs::write(folder.html(), report.html())?;
    Ok(report)
}

/// The `n`th phrase, from `file`: brought in, planned at the kappa it needs, played.
fn play(opts: &RepertoireOptions, folder: &RepertoireFolder, n: usize, file: &Path) -> Phrase {
    let stem = file.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let piece = repertoire::piece_of(&stem);
    let mut phrase = Phrase {
        file: file.display().to_string(),
        piece: piece.to_owned(),
        asks: Asks::default(),
        kappa: None,
        played: None,
        refused: None,
    };
    let (run, run_folder) = folder.phrase(n, file);
    let score = match bring_in(&opts.import, file, &run_folder) {
        Ok(s) => s,
        Err(e) => {
            phrase.refused = Some((Stage::Import, format!("{e:#}")));
            return phrase;
        }
    };
    phrase.asks = Asks::of(&score);
    let (mut score, mut rig) = (score, opts.rig.clone());
    let (out, mode) = (run_folder.root.clone(), score.mode_summary());
    let played = match &opts.live {
        // The kappa searched on the instrument vision finds on the twin.
        None => {
            let sim = SimulateOptions {
                score,
                rig: rig.clone(),
                trials: 1,
                world: opts.world.clone(),
                out,
                schedule: None,
                auto_kappa: true,
                verbose: false,
            };
            simulate(&sim).map(|s| {
                phrase.kappa = Some(s.kappa);
                (s.performance, s.schedule)
            })
        }
        // The live session locates the instrument itself: the kappa searched on the nominal one,
        // then again on the located one.
        Some(live) => {
            if let Err(e) = crate::commands::auto_kappa(&mut score, &mut rig) {
                phrase.refused = Some((Stage::Plan, e.to_string()));
                return phrase;
            }
            phrase.kappa = Some(score.kappa);
            let perform = PerformOptions {
                bin_dir: live.bin_dir.clone(),
                auto_kappa: true,
                ..PerformOptions::on_twin(score, rig.clone(), 1, opts.world.seed, out, None, live.node_timeout)
            };
            crate::drivers::perform::perform(&perform, live.cancel.clone())
                .and_then(|p| Ok((p, run_folder.schedule().context("the schedule played")?)))
        }
    }
    .and_then(|(performance, schedule)| {
        performance.write(&run_folder, &rig, &phrase.file, mode, Some(opts.calibration.clone()))?;
        Ok((performance, schedule))
    });
    match played {
        Ok((performance, schedule)) => {
            phrase.kappa = Some(schedule.kappa);
            phrase.played = Some(Played::of(run, &schedule, &performance.trials[0]));
        }
        Err(e) if e.downcast_ref::<PlanRefused>().is_some() => phrase.refused = Some((Stage::Plan, e.to_string())),
        Err(e) => phrase.refused = Some((Stage::Run, format!("{e:#}"))),
    }
    phrase
}

/// The score of `file`: a score TOML as it is, MusicXML imported (its TOML kept in `folder`).
fn bring_in(rules: &ImportRules, file: &Path, folder: &RunFolder) -> anyhow::Result<Score> {
    let musicxml = file.extension().is_some_and(|x| repertoire::MUSICXML.contains(&&*x.to_string_lossy()));
    if !musicxml {
        return Ok(load_score(file)?);
    }
    let stem = file.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let options = repertoire::options_for(&stem, rules.line.as_ref(), rules.table.as_ref(), rules.key, &rules.base);
    let imported = repertoire::import_file(file, &options)?;
    std::fs::create_dir_all(&folder.root)?;
    let toml = folder.root.join("score.toml");
    std::fs::write(&toml, &imported.toml)?;
    Ok(parse_score(&imported.toml, &toml.display().to_string())?)
}
