//! A mesh coloured by a per-vertex value, rendered to an RGBA image: an orthographic front view,
//! a z-buffer, colours interpolated across each triangle and a headlight's Lambert shading. The
//! report's heat maps of per-vertex error; no GPU, no window, the same pixels on every machine.

use crate::model::UpAxis;

/// The colour map of every heat map and of the report's player (which is handed this table):
/// dark blue (0) through teal and yellow to red (1), readable on white and grey.
pub const COLOUR_MAP: [[f32; 3]; 6] = [
    [0.19, 0.21, 0.58],
    [0.13, 0.47, 0.71],
    [0.16, 0.69, 0.60],
    [0.65, 0.83, 0.27],
    [0.99, 0.75, 0.18],
    [0.84, 0.15, 0.12],
];

/// The colour of `t` in [0, 1] (clamped) on `COLOUR_MAP`, linearly between its entries.
pub fn colour(t: f64) -> [f32; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let x = t * (COLOUR_MAP.len() - 1) as f64;
    let i = (x.floor() as usize).min(COLOUR_MAP.len() - 2);
    let u = (x - i as f64) as f32;
    std::array::from_fn(|k| COLOUR_MAP[i][k] * (1.0 - u) + COLOUR_MAP[i + 1][k] * u)
}

/// Which side of the mesh a heat map shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Seen along -z for a Y-up mesh (along +y for Z-up): its front.
    Front,
    /// From behind: what the front view hides.
    Back,
}

/// Screen axes of a view: (right, up, towards the viewer) as indices and signs.
fn view_axes(up: Option<UpAxis>, side: Side) -> [(usize, f32); 3] {
    let flip = if side == Side::Back { -1.0 } else { 1.0 };
    match up {
        Some(UpAxis::Z) => [(0, flip), (2, 1.0), (1, -flip)],
        _ => [(0, flip), (1, 1.0), (2, flip)],
    }
}

/// `points` (one frame) with `triangles`, each vertex coloured by `values[v] / scale` on the
/// colour map, seen from `side`, fitted into `width x height` pixels on a white background.
/// Row-major RGBA, top row first.
#[allow(clippy::too_many_arguments)]
pub fn render_heat_map(points: &[[f32; 3]], triangles: &[[u32; 3]], values: &[f64], scale: f64, up: Option<UpAxis>, side: Side, width: usize, height: usize) -> Vec<u8> {
    let axes = view_axes(up, side);
    let view: Vec<[f32; 3]> = points.iter().map(|p| std::array::from_fn(|k| p[axes[k].0] * axes[k].1)).collect();
    let (lo, hi) = crate::model::bounds_of(&view);
    let margin = 0.04 * width.min(height) as f32;
    let span = ((hi[0] - lo[0]) / (width as f32 - 2.0 * margin)).max((hi[1] - lo[1]) / (height as f32 - 2.0 * margin)).max(f32::MIN_POSITIVE);
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    // Pixel coordinates (x right, y down) and depth (larger is nearer).
    let screen: Vec<[f32; 3]> = view
        .iter()
        .map(|p| [width as f32 / 2.0 + (p[0] - centre[0]) / span, height as f32 / 2.0 - (p[1] - centre[1]) / span, p[2]])
        .collect();
    let colours: Vec<[f32; 3]> = values.iter().map(|&v| colour(v / scale.max(f64::MIN_POSITIVE))).collect();
    let mut depth = vec![f32::NEG_INFINITY; width * height];
    let mut image = vec![255u8; width * height * 4];
    for t in triangles {
        let [a, b, c] = t.map(|i| i as usize);
        let (pa, pb, pc) = (screen[a], screen[b], screen[c]);
        // Lambert shading under a headlight, by the face normal in view space (either side lit).
        let (e1, e2) = (sub(&view[b], &view[a]), sub(&view[c], &view[a]));
        let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        let length = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if length == 0.0 {
            continue;
        }
        let shade = 0.35 + 0.65 * (n[2] / length).abs();
        let area = edge(&pa, &pb, &pc);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = pa[0].min(pb[0]).min(pc[0]).floor().max(0.0) as usize;
        let x1 = (pa[0].max(pb[0]).max(pc[0]).ceil() as usize).min(width.saturating_sub(1));
        let y0 = pa[1].min(pb[1]).min(pc[1]).floor().max(0.0) as usize;
        let y1 = (pa[1].max(pb[1]).max(pc[1]).ceil() as usize).min(height.saturating_sub(1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = [x as f32 + 0.5, y as f32 + 0.5, 0.0];
                let (wa, wb, wc) = (edge(&pb, &pc, &p) / area, edge(&pc, &pa, &p) / area, edge(&pa, &pb, &p) / area);
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                let z = wa * pa[2] + wb * pb[2] + wc * pc[2];
                let pixel = y * width + x;
                if z <= depth[pixel] {
                    continue;
                }
                depth[pixel] = z;
                for k in 0..3 {
                    let c = (wa * colours[a][k] + wb * colours[b][k] + wc * colours[c][k]) * shade;
                    image[pixel * 4 + k] = (c.clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
    }
    image
}

fn sub(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Twice the signed area of (a, b, p) in screen space.
fn edge(a: &[f32; 3], b: &[f32; 3], p: &[f32; 3]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_colour_map_runs_from_its_first_to_its_last_entry() {
        assert_eq!(colour(0.0), COLOUR_MAP[0]);
        assert_eq!(colour(1.0), COLOUR_MAP[5]);
        assert_eq!(colour(7.0), COLOUR_MAP[5]);
        let mid = colour(0.1);
        assert!((mid[0] - (0.19 * 0.5 + 0.13 * 0.5)).abs() < 1e-6);
    }

    #[test]
    fn a_square_facing_the_viewer_is_drawn_in_its_vertices_colours_and_the_rest_stays_white() {
        // A unit square in the xy plane (Y up), its left side at 0 and its right side at the top of the scale.
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let triangles = [[0, 1, 2], [0, 2, 3]];
        let image = render_heat_map(&points, &triangles, &[0.0, 1.0, 1.0, 0.0], 1.0, None, Side::Front, 100, 50);
        let pixel = |x: usize, y: usize| &image[(y * 100 + x) * 4..(y * 100 + x) * 4 + 3];
        // The square is fitted to the height: 46 pixels centred, so x 2..48 is white on the left.
        assert_eq!(pixel(5, 25), [255, 255, 255]);
        let left = pixel(27, 25);
        let right = pixel(72, 25);
        let expect = |c: [f32; 3]| c.map(|x| (x * 255.0).round() as u8);
        for k in 0..3 {
            assert!((left[k] as i32 - expect(COLOUR_MAP[0])[k] as i32).abs() <= 12, "{left:?}");
            assert!((right[k] as i32 - expect(COLOUR_MAP[5])[k] as i32).abs() <= 12, "{right:?}");
        }
        // From behind, left and right swap.
        let back = render_heat_map(&points, &triangles, &[0.0, 1.0, 1.0, 0.0], 1.0, None, Side::Back, 100, 50);
        assert_eq!(&back[(25 * 100 + 72) * 4..(25 * 100 + 72) * 4 + 3], left);
        assert_eq!(&back[(25 * 100 + 27) * 4..(25 * 100 + 27) * 4 + 3], right);
    }
}
