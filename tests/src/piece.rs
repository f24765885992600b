//! The test piece: a hundred events in zheng diao with what real pieces ask of the whole loop,
//! written out as a score file for the simulated and the live run to play alike.

/// One note: string, articulation (`o` open, `h` harmonic, `s` stopped) and hui (0 when open).
type Note = (u8, char, f64);

/// An event: its note, inter-onset interval and, for a chord, the other string's note.
type Entry = (Note, f64, Option<Note>);

const O: char = 'o';
const H: char = 'h';
const S: char = 's';

/// Two octave chords (strings 1 and 6, 2 and 7: the upper string's partials on the lower one's
/// even partials), five other chords of open strings, chords over a stopped note and over a
/// harmonic, harmonics at hui 4, 5, 7,
/// 9, 10 and 12, stopped notes at fen positions, and two runs of 0.125 s notes.
const PIECE: &[Entry] = &[
    // The opening: the octave chord, then harmonics across the hui.
    ((1, O, 0.0), 1.0, Some((6, O, 0.0))),
    ((7, H, 7.0), 0.8, None),
    ((6, H, 7.0), 0.8, None),
    ((5, H, 9.0), 0.8, None),
    ((4, H, 10.0), 0.8, None),
    ((3, H, 12.0), 0.8, None),
    ((2, H, 5.0), 0.8, None),
    ((1, H, 4.0), 1.0, None),
    ((6, H, 9.0), 0.8, None),
    ((5, H, 10.0), 0.8, None),
    ((4, H, 12.0), 0.8, None),
    ((2, O, 0.0), 1.0, Some((7, O, 0.0))),
    ((7, O, 0.0), 0.6, None),
    ((6, O, 0.0), 0.6, None),
    // Stopped notes at fen positions, open strings between them, chords over the left hand.
    ((7, S, 9.5), 0.8, None),
    ((6, S, 10.8), 0.8, None),
    ((5, S, 7.6), 0.8, None),
    ((4, S, 8.5), 0.8, None),
    ((3, O, 0.0), 0.5, None),
    ((4, O, 0.0), 0.5, None),
    ((7, S, 11.2), 0.8, None),
    ((6, S, 12.4), 0.8, None),
    ((5, S, 9.8), 0.8, None),
    ((4, S, 10.5), 0.8, None),
    ((3, S, 9.0), 0.8, None),
    ((2, S, 10.8), 0.8, None),
    ((2, O, 0.0), 1.0, Some((7, S, 9.0))),
    ((3, O, 0.0), 1.0, Some((5, H, 7.0))),
    ((1, O, 0.0), 0.6, None),
    ((2, O, 0.0), 0.6, None),
    // The first fast run.
    ((7, O, 0.0), 0.125, None),
    ((6, O, 0.0), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((3, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((6, O, 0.0), 0.125, None),
    ((5, S, 10.8), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((3, O, 0.0), 0.125, None),
    ((4, S, 9.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((3, O, 0.0), 0.125, None),
    ((2, O, 0.0), 1.0, None),
    // Harmonics again, on other strings, and two chords.
    ((7, H, 4.0), 0.8, None),
    ((6, H, 5.0), 0.8, None),
    ((5, H, 12.0), 0.8, None),
    ((4, H, 9.0), 0.8, None),
    ((3, H, 7.0), 0.8, None),
    ((2, H, 10.0), 0.8, None),
    ((1, H, 7.0), 1.0, None),
    ((2, O, 0.0), 1.0, Some((6, O, 0.0))),
    ((1, O, 0.0), 1.0, Some((5, O, 0.0))),
    ((5, S, 8.5), 0.8, None),
    ((6, S, 9.5), 0.8, None),
    ((7, S, 10.8), 0.8, None),
    ((6, O, 0.0), 0.6, None),
    ((5, O, 0.0), 0.6, None),
    ((4, S, 7.6), 0.8, None),
    ((3, S, 10.5), 0.8, None),
    // The second fast run.
    ((6, O, 0.0), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((3, O, 0.0), 0.125, None),
    ((2, O, 0.0), 0.125, None),
    ((3, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((6, S, 10.8), 0.125, None),
    ((6, O, 0.0), 0.125, None),
    ((5, O, 0.0), 0.125, None),
    ((4, O, 0.0), 0.125, None),
    ((3, O, 0.0), 1.0, None),
    // The close: stopped and open notes, harmonics, the octave chords.
    ((7, S, 9.0), 0.8, None),
    ((7, S, 8.5), 0.8, None),
    ((6, S, 11.2), 0.8, None),
    ((5, O, 0.0), 0.6, None),
    ((4, O, 0.0), 0.6, None),
    ((4, H, 7.0), 0.8, None),
    ((5, H, 7.0), 0.8, None),
    ((6, H, 12.0), 0.8, None),
    ((7, H, 9.0), 0.8, None),
    ((3, O, 0.0), 1.0, Some((7, H, 7.0))),
    ((2, S, 9.5), 0.8, None),
    ((3, S, 12.4), 0.8, None),
    ((4, O, 0.0), 0.6, None),
    ((5, O, 0.0), 0.6, None),
    ((6, O, 0.0), 0.6, None),
    ((7, O, 0.0), 0.6, None),
    ((3, O, 0.0), 1.0, Some((7, O, 0.0))),
    ((5, H, 5.0), 0.8, None),
    ((6, H, 4.0), 0.8, None),
    ((4, S, 9.8), 0.8, None),
    ((3, O, 0.0), 0.6, None),
    ((2, O, 0.0), 0.6, None),
    ((1, O, 0.0), 0.8, None),
    ((5, S, 9.0), 0.8, None),
    ((4, O, 0.0), 0.6, None),
    ((2, O, 0.0), 2.0, Some((5, O, 0.0))),
];

/// The score file of the test piece.
pub fn test_piece() -> String {
    let fields = |(string, mode, hui): Note| {
        let mode = match mode {
            O => "open",
            H => "harmonic",
            _ => "stopped",
        };
        let hui = if hui > 0.0 { format!(", hui = {hui}") } else { String::new() };
        format!("string = {string}, mode = \"{mode}\"{hui}")
    };
    let mut toml = String::from(
        "title = \"The test piece: chords, harmonics at six hui, stopped notes at fen, fast runs\"\n\
         tuning = \"zheng-diao\"\n\n[defaults]\nfinger = \"middle\"\n",
    );
    for (k, &(note, ioi, with)) in PIECE.iter().enumerate() {
        // The event's own fields one per line, a chord's other note as an inline table.
        let own = fields(note).replace(", ", "\n");
        toml += &format!("\n[[event]]  # {}\n{own}\nioi = {ioi}\n", k + 1);
        if let Some(other) = with {
            toml += &format!("with = {{ {} }}\n", fields(other));
        }
    }
    toml
}

/// How many notes the piece holds (a chord is two) and of them chords, harmonics and stopped.
pub fn counts() -> (usize, usize, usize, usize) {
    let notes = || PIECE.iter().flat_map(|(n, _, w)| std::iter::once(*n).chain(*w));
    let chords = PIECE.iter().filter(|e| e.2.is_some()).count();
    (notes().count(), chords, notes().filter(|n| n.1 == H).count(), notes().filter(|n| n.1 == S).count())
}
