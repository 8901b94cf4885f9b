//! The session with a phone: orientations in the words of a person holding one. (The phone
//! is read by the daemon's input task, [`crate::io::serial`], like any other input.)
//!
//! A phone's accelerometer axes are fixed by the operating system (Android and iOS agree):
//! +X points out of the right edge, +Y out of the top edge, +Z out of the screen. So "+Z up"
//! is "screen up", "+Y up" is "standing on its bottom edge", "+X up" is "lying on its left
//! side" — words a person can follow without knowing what an axis is.

use crate::pipeline::Suggestion;

/// The side of the phone that +X, +Y or +Z (or their negatives) points out of.
fn side(i: usize, positive: bool) -> &'static str {
    match (i, positive) {
        (0, true) => "right edge",
        (0, false) => "left edge",
        (1, true) => "top edge",
        (1, false) => "bottom edge",
        (2, true) => "screen",
        _ => "back",
    }
}

/// The phone's words for the reference direction nearest to `up`.
pub fn phone_words(up: [f64; 3]) -> String {
    let r = super::drawing::nearest_reference(up);
    let axes: Vec<(usize, bool)> = (0..3)
        .filter(|i| r[*i] != 0.0)
        .map(|i| (i, r[i] > 0.0))
        .collect();
    let face = |i: usize, p: bool| match (i, p) {
        (2, true) => "screen up (lying on its back)".to_string(),
        (2, false) => "screen down (lying on its face)".to_string(),
        (1, true) => "standing on its bottom edge (upright)".to_string(),
        (1, false) => "standing on its top edge (upside down)".to_string(),
        (0, true) => "lying on its left side (right edge up)".to_string(),
        _ => "lying on its right side (left edge up)".to_string(),
    };
    match axes.as_slice() {
        [(i, p)] => face(*i, *p),
        [(i, p), (j, q)] => format!(
            "tilted halfway between {} up and {} up",
            side(*i, *p),
            side(*j, *q)
        ),
        [(_, px), (_, py), (_, pz)] => format!(
            "balanced on a corner: the {} {} corner up, {} tilted up",
            if *py { "top" } else { "bottom" },
            if *px { "right" } else { "left" },
            if *pz { "screen" } else { "back" },
        ),
        _ => "any way you like".into(),
    }
}

/// The instruction block for a phone: words and a picture of the phone.
pub fn instruction_lines(s: &Suggestion) -> Vec<String> {
    let name = phone_words(s.dir);
    let mut out = vec![format!("NEXT ▶ hold the phone {name}")];
    out.extend(phone_drawing(s.dir));
    out
}

/// A small ASCII picture of the phone in the orientation nearest to `up`, with the sides that
/// point up named (at most 40 columns, 7 lines).
pub fn phone_drawing(up: [f64; 3]) -> Vec<String> {
    let r = super::drawing::nearest_reference(up);
    let ups: Vec<&str> = (0..3)
        .filter(|i| r[*i] != 0.0)
        .map(|i| side(i, r[i] > 0.0))
        .collect();
    let flat = |top: &str| {
        vec![
            "        ^ up".to_string(),
            "   +----------------+".to_string(),
            format!("   |{:^16}|", top),
            "   +----------------+".to_string(),
            "  ~~~~~~~~~~~~~~~~~~~~  table".to_string(),
        ]
    };
    let standing = |top: &str, bottom: &str| {
        vec![
            format!("      ^ up   {top}"),
            "     +----+".to_string(),
            "     |    |".to_string(),
            "     |    |".to_string(),
            format!("     +----+ {bottom} on the table"),
            "  ~~~~~~~~~~~~".to_string(),
        ]
    };
    match ups.as_slice() {
        ["screen"] => flat("screen"),
        ["back"] => flat("back"),
        ["top edge"] => standing("top edge", "bottom edge"),
        ["bottom edge"] => standing("bottom edge", "top edge"),
        ["right edge"] => standing("right edge", "left edge"),
        ["left edge"] => standing("left edge", "right edge"),
        [a, b] => vec![
            "        ^ up".to_string(),
            format!("  {a} up  /\\  {b} up"),
            "         /  \\".to_string(),
            "         \\  /   on the opposite edge".to_string(),
            "  ~~~~~~~~\\/~~~~~~~~  table".to_string(),
        ],
        [a, b, c] => vec![
            "        ^ up".to_string(),
            format!("  {a}, {b} and {c} up"),
            "          /\\".to_string(),
            "          \\/   on the opposite corner".to_string(),
            "  ~~~~~~~~~~~~~~~~  table".to_string(),
        ],
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phone_words_name_faces_edges_and_corners() {
        assert_eq!(
            phone_words([0.0, 0.0, 1.0]),
            "screen up (lying on its back)"
        );
        assert_eq!(
            phone_words([0.0, 0.0, -1.0]),
            "screen down (lying on its face)"
        );
        assert_eq!(
            phone_words([0.0, 1.0, 0.0]),
            "standing on its bottom edge (upright)"
        );
        assert_eq!(
            phone_words([1.0, 0.0, 0.0]),
            "lying on its left side (right edge up)"
        );
        assert_eq!(
            phone_words([0.0, 0.7, 0.7]),
            "tilted halfway between top edge up and screen up"
        );
        assert_eq!(
            phone_words([-0.6, -0.6, 0.6]),
            "balanced on a corner: the bottom left corner up, screen tilted up"
        );
        // Every one of the 26 directions has words and a picture within 40 columns.
        for r in crate::poses::reference_directions() {
            assert!(!phone_words(r).is_empty());
            let d = phone_drawing(r);
            assert!(!d.is_empty());
            assert!(d.iter().all(|l| l.chars().count() <= 40), "{d:?}");
        }
    }
}
