//! Real pieces in: MusicXML read as written events, the key and tuning of a metadata line, the
//! positions that sound a pitch and the phrase's choice among them, and the score TOML written.

pub mod import;
pub mod musicxml;
pub mod positions;
pub mod tuning_line;

pub use import::{ImportError, Imported, Octave, Options, import};
pub use tuning_line::{Key, TuningLine, TuningTable};
