//! `guqin vision DIR`: vision on one recorded frame folder, without a bus: what the vision node
//! would publish, written as a run folder's `geometry.json` and `vision-overlay.png`.

use std::path::PathBuf;

use anyhow::Context;
use guqin_core::geometry::GuqinGeometry;
use run::folder::RunFolder;
use run::records::VisionRecord;

use super::shared;

#[derive(clap::Args)]
pub struct Args {
    /// A frame folder: color.png, depth.png (16-bit, mm), camera.json (as the rig's [camera]).
    dir: PathBuf,
    /// Where geometry.json and vision-overlay.png go (default runs/vision-<time>).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long)]
    rig_file: Option<PathBuf>,
    /// A geometry.json of the instrument's true placement (the twin's, or a lab's measured one):
    /// say how far what vision found is from it.
    #[arg(long)]
    truth: Option<PathBuf>,
}

impl Args {
    pub fn run(self) -> anyhow::Result<()> {
        let rig = shared::rig(self.rig_file.as_deref())?;
        let frame = guqin_core::frame_folder::read(&self.dir)?;
        let truth = self.truth.as_deref().map(read_geometry).transpose()?;
        let folder = self.out.map_or_else(|| RunFolder::default_for(std::path::Path::new("vision")), RunFolder::new);
        std::fs::create_dir_all(&folder.root).with_context(|| format!("creating {}", folder.root.display()))?;
        let mut sight = vision::node::Sight::default();
        let found = sight.take(vision::node::Seen::of(&frame, &rig)).cloned().map_err(str::to_owned);
        if let Some(overlay) = &sight.overlay {
            std::fs::write(folder.vision_overlay(), &overlay.png)
                .with_context(|| format!("writing {}", folder.vision_overlay().display()))?;
        }
        let geometry = found.map_err(|why| {
            anyhow::anyhow!(
                "{}: the instrument was not found: {why} (the overlay is in {})",
                self.dir.display(),
                folder.vision_overlay().display()
            )
        })?;
        run::records::write(&folder.geometry(), &VisionRecord::of(&geometry))?;
        println!("{}: instrument located; {}", self.dir.display(), folder.geometry().display());
        if let Some(u) = &geometry.uncertainty {
            println!("{}", u.summary());
        }
        if let Some(t) = truth {
            let a = geometry.accuracy(&t);
            println!(
                "against {}: strings {:.3} mm rms, hui {:.3} mm max, pose {:.4} deg",
                self.truth.as_deref().unwrap_or(&self.dir).display(),
                a.string_rms_mm,
                a.hui_max_mm,
                a.pose_deg
            );
        }
        Ok(())
    }
}

fn read_geometry(path: &std::path::Path) -> anyhow::Result<GuqinGeometry> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    // A geometry.json's string frames are derived from its geometry: the geometry is enough.
    serde_json::from_slice(&bytes).with_context(|| format!("{}: not a geometry", path.display()))
}
