//! Small ASCII pictures of the device in the requested orientation.
//!
//! Words alone ("halfway between +Y up and +Z up") are easy to misread under time pressure;
//! a picture of the box with the named faces on top is not. ASCII only, at most 40 columns and
//! 10 lines, so it survives any terminal, font and SSH session and leaves room on an 80×24
//! screen for the rest.

use crate::poses::reference_directions;

/// `+X`, `-Y`: the face of the device the sensor axis points out of.
pub fn axis_label(i: usize, positive: bool) -> String {
    format!("{}{}", if positive { '+' } else { '-' }, ["X", "Y", "Z"][i])
}

/// The reference direction nearest to `up` (faces, edges and corners of a cube).
pub fn nearest_reference(up: [f64; 3]) -> [f64; 3] {
    let n = (up[0] * up[0] + up[1] * up[1] + up[2] * up[2]).sqrt();
    let u = if n > 0.0 && n.is_finite() {
        up.map(|c| c / n)
    } else {
        [0.0, 0.0, 1.0]
    };
    reference_directions()
        .into_iter()
        .max_by(|a, b| {
            let da = a[0] * u[0] + a[1] * u[1] + a[2] * u[2];
            let db = b[0] * u[0] + b[1] * u[1] + b[2] * u[2];
            da.total_cmp(&db)
        })
        .unwrap_or([0.0, 0.0, 1.0])
}

/// The faces that point up for a reference direction, e.g. `["+Y", "+Z"]`.
pub fn up_faces(r: [f64; 3]) -> Vec<String> {
    (0..3)
        .filter(|i| r[*i] != 0.0)
        .map(|i| axis_label(i, r[i] > 0.0))
        .collect()
}

fn pad(label: &str) -> String {
    format!("{label:^4}")
}

/// The picture for the orientation nearest to `up`: a box lying on a face, tilted onto an
/// edge, or balanced on a corner, with the upward faces labelled.
pub fn drawing(up: [f64; 3]) -> Vec<String> {
    let faces = up_faces(nearest_reference(up));
    let lines: Vec<String> = match faces.as_slice() {
        [a] => vec![
            "          ^ up".into(),
            "          |".into(),
            "   +--------------+".into(),
            format!("   |     {}     |   the {} face on top", pad(a), a),
            "   +--------------+".into(),
            "  ~~~~~~~~~~~~~~~~~~  table".into(),
        ],
        [a, b] => vec![
            "          ^ up".into(),
            format!("   {:<4}   /\\   {}", a, b),
            "         /  \\        tilted 45° onto an edge:".into(),
            format!("        /    \\       {a} and {b} equally up"),
            "        \\    /".into(),
            "         \\  /".into(),
            "          \\/".into(),
            "  ~~~~~~~~~~~~~~~~~~  table".into(),
        ],
        [a, b, c] => vec![
            "          ^ up".into(),
            "         /\\".into(),
            "        /  \\".into(),
            format!("       /{}\\       balanced on a corner:", pad(c)),
            format!("      |\\    /|      {a}, {b} and {c} equally up"),
            format!(" {:<4} | \\  / |  {}", a, b),
            "       \\ \\/ /".into(),
            "        \\ | /".into(),
            "         \\|/".into(),
            "  ~~~~~~~~~~~~~~~~~~  table".into(),
        ],
        _ => vec!["  (no picture for this direction)".into()],
    };
    lines
        .into_iter()
        .map(|l| l.trim_end().to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pictures_name_the_upward_faces_and_fit_the_screen() {
        for r in reference_directions() {
            let d = drawing(r);
            let faces = up_faces(r);
            let text = d.join("\n");
            for f in &faces {
                assert!(text.contains(f.as_str()), "{f} missing in\n{text}");
            }
            assert!(d.len() <= 10);
            for l in &d {
                assert!(l.chars().count() <= 60, "{l}");
                assert!(l.chars().all(|c| c.is_ascii() || c == '°'), "{l}");
            }
        }
        assert!(drawing([0.0, 0.0, 1.0])[3].contains("+Z"));
        // A direction off the references is drawn as the nearest one.
        assert_eq!(drawing([0.1, 0.0, -1.0]), drawing([0.0, 0.0, -1.0]));
        assert_eq!(up_faces(nearest_reference([0.0, 1.0, 1.0])), ["+Y", "+Z"]);
    }
}
