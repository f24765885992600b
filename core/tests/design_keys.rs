//! The design page names every key expression the code defines: each key `Keys::every` builds
//! must be written on `docs/src/design.md` in backticks, as it is or with `{name}` standing for
//! one path segment (`ack/{node}`); a wildcard key is written as it is (`ack/*`).

use guqin_core::protocol::Keys;

fn design_page() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/src/design.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The backticked spans of `text`.
fn code_spans(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

/// Whether `key` (relative to the rig) is `pattern`, where `{...}` is one segment without a
/// wildcard.
fn names(pattern: &str, key: &str) -> bool {
    let (p, k): (Vec<&str>, Vec<&str>) = (pattern.split('/').collect(), key.split('/').collect());
    p.len() == k.len()
        && p.iter()
            .zip(&k)
            .all(|(p, k)| p == k || (p.starts_with('{') && p.ends_with('}') && !k.is_empty() && !k.contains('*')))
}

#[test]
fn every_key_the_code_defines_is_on_the_design_page() {
    let page = design_page();
    let spans = code_spans(&page);
    let keys = Keys::new("default").unwrap();
    let every = keys.every();
    assert!(every.len() > 30, "the keys module builds {} keys", every.len());
    let missing: Vec<&str> =
        every.iter().map(|k| keys.relative(k)).filter(|k| !spans.iter().any(|s| names(s, k))).collect();
    assert!(missing.is_empty(), "keys the design page (docs/src/design.md) does not name: {missing:?}");
}

#[test]
fn a_pattern_names_one_segment_and_no_wildcard() {
    assert!(names("ack/{node}", "ack/arm-left"));
    assert!(!names("ack/{node}", "ack/*"));
    assert!(!names("ack/{node}", "ack/arm-left/x"));
    assert!(names("**", "**"));
    assert!(!names("arm/left/state", "arm/right/state"));
}
