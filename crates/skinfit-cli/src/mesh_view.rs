//! The rest mesh as SVG triangles in orthographic front and side views, shaded by each
//! vertex's error or coloured by its dominant bone.
//!
//! Front looks along −z (x right, y up), side along −x (z left, y up); triangles are drawn
//! far to near (painter's algorithm, by mean depth). A mesh of more than [`MAX_TRIANGLES`] is
//! first simplified by vertex clustering (vertices snapped to a grid cell share one point:
//! the mean of its vertices, with their mean error and the first one's bone; triangles that
//! collapse are dropped), so the page stays small on big meshes.

use std::collections::HashMap;
use std::fmt::Write as _;

/// Most triangles drawn per view.
pub const MAX_TRIANGLES: usize = 6000;
/// Size of one view (the longer side, pixels).
const SIZE: f64 = 340.0;

/// The two directions a mesh is seen from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Front,
    Side,
}

/// How triangles are coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Colouring {
    /// By the mean of the corners' error, 0 to the largest (dark blue → yellow).
    Error,
    /// By the corners' dominant bone (the first corner's), a distinct hue per bone.
    Bone,
}

/// What is drawn: positions, triangles, one error and one dominant bone per vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub error: Vec<f64>,
    pub bone: Vec<u32>,
}

impl Mesh {
    /// The mesh with at most about `budget` triangles (itself when it has no more).
    pub fn simplified(&self, budget: usize) -> Mesh {
        if self.triangles.len() <= budget || self.positions.is_empty() {
            return self.clone();
        }
        let (lo, hi) = bounds(&self.positions);
        let extent = (0..3)
            .map(|k| hi[k] - lo[k])
            .fold(0.0, f64::max)
            .max(1e-300);
        // halve the cell count until the triangles fit
        let mut cells = (budget as f64).sqrt().ceil() as usize * 2;
        loop {
            let m = self.clustered(&lo, extent / cells as f64);
            if m.triangles.len() <= budget || cells <= 2 {
                return m;
            }
            cells = cells * 3 / 4;
        }
    }

    fn clustered(&self, lo: &[f64; 3], cell: f64) -> Mesh {
        let mut index: HashMap<[i64; 3], u32> = HashMap::new();
        let mut map = Vec::with_capacity(self.positions.len());
        let mut out = Mesh {
            positions: Vec::new(),
            triangles: Vec::new(),
            error: Vec::new(),
            bone: Vec::new(),
        };
        let mut count: Vec<f64> = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            let key = [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i64);
            let j = *index.entry(key).or_insert_with(|| {
                out.positions.push([0.0; 3]);
                out.error.push(0.0);
                out.bone.push(self.bone[i]);
                count.push(0.0);
                (out.positions.len() - 1) as u32
            });
            let j_ = j as usize;
            for (o, x) in out.positions[j_].iter_mut().zip(p) {
                *o += x;
            }
            out.error[j_] += self.error[i];
            count[j_] += 1.0;
            map.push(j);
        }
        for (j, c) in count.iter().enumerate() {
            out.positions[j].iter_mut().for_each(|x| *x /= c);
            out.error[j] /= c;
        }
        let mut seen = std::collections::HashSet::new();
        for t in &self.triangles {
            let m = t.map(|v| map[v as usize]);
            if m[0] != m[1] && m[1] != m[2] && m[0] != m[2] {
                let mut key = m;
                key.sort_unstable();
                if seen.insert(key) {
                    out.triangles.push(m);
                }
            }
        }
        out
    }
}

/// One view as an SVG element, `title` as its caption.
pub fn view_svg(mesh: &Mesh, view: View, colouring: Colouring, title: &str) -> String {
    let project = |p: &[f64; 3]| -> (f64, f64, f64) {
        match view {
            View::Front => (p[0], p[1], p[2]),
            View::Side => (-p[2], p[1], p[0]),
        }
    };
    let pts: Vec<(f64, f64, f64)> = mesh.positions.iter().map(project).collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        lo = [lo[0].min(p.0), lo[1].min(p.1)];
        hi = [hi[0].max(p.0), hi[1].max(p.1)];
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-300);
    let scale = SIZE / extent;
    let (w, h) = (
        ((hi[0] - lo[0]) * scale).max(1.0) + 8.0,
        ((hi[1] - lo[1]) * scale).max(1.0) + 8.0,
    );
    let xy = |p: &(f64, f64, f64)| (4.0 + (p.0 - lo[0]) * scale, 4.0 + (hi[1] - p.1) * scale);
    let top = mesh.error.iter().copied().fold(0.0, f64::max);
    let mut order: Vec<(f64, usize)> = mesh
        .triangles
        .iter()
        .enumerate()
        .map(|(k, t)| (t.iter().map(|&v| pts[v as usize].2).sum::<f64>(), k))
        .collect();
    // far first: the camera looks along −depth
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut svg = format!(
        "<figure style=\"display:inline-block;margin:0 12px 8px 0\"><svg width=\"{w:.0}\" height=\"{h:.0}\" role=\"img\" aria-label=\"{title}\">"
    );
    for &(_, k) in &order {
        let t = mesh.triangles[k];
        let c = [0, 1, 2].map(|j| xy(&pts[t[j] as usize]));
        let colour = match colouring {
            Colouring::Error => {
                let e = t.iter().map(|&v| mesh.error[v as usize]).sum::<f64>() / 3.0;
                ramp(if top > 0.0 { e / top } else { 0.0 })
            }
            Colouring::Bone => {
                let p: Vec<[f64; 3]> = t.iter().map(|&v| mesh.positions[v as usize]).collect();
                bone_colour(mesh.bone[t[0] as usize], facing(&p, view))
            }
        };
        let _ = write!(
            svg,
            "<polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"{colour}\" stroke=\"{colour}\" stroke-width=\"0.4\"/>",
            c[0].0, c[0].1, c[1].0, c[1].1, c[2].0, c[2].1
        );
    }
    let _ = write!(svg, "</svg><figcaption>{title}</figcaption></figure>");
    svg
}

/// A colour bar for [`Colouring::Error`] from 0 to `top` (model units).
pub fn error_legend(top: f64) -> String {
    let mut svg =
        String::from("<svg width=\"360\" height=\"34\" role=\"img\" aria-label=\"error scale\">");
    for k in 0..60 {
        let _ = write!(
            svg,
            "<rect x=\"{}\" y=\"0\" width=\"5\" height=\"14\" fill=\"{}\"/>",
            k * 5,
            ramp(k as f64 / 59.0)
        );
    }
    let _ = write!(
        svg,
        "<text x=\"0\" y=\"28\">0</text><text x=\"300\" y=\"28\" text-anchor=\"end\">{top:.3e} (vertex RMS distance)</text></svg>"
    );
    svg
}

/// |cos| of the angle between a triangle's normal and the view direction (1 = facing).
fn facing(p: &[[f64; 3]], view: View) -> f64 {
    let u = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
    let v = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len == 0.0 {
        return 1.0;
    }
    let along = match view {
        View::Front => n[2],
        View::Side => n[0],
    };
    (along / len).abs()
}

/// 0 → dark blue, 0.5 → teal, 1 → yellow (perceptually ordered, like viridis).
fn ramp(t: f64) -> String {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let c = [0, 1, 2].map(|k| (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k])).round() as u8);
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Bone b's hue (golden-angle steps, so neighbours differ), darker where the surface turns
/// away (`facing` < 1).
fn bone_colour(b: u32, facing: f64) -> String {
    let hue = (b as f64 * 137.508) % 360.0;
    let light = 0.35 + 0.3 * facing;
    let (s, l) = (0.65, light);
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let x = c * (1.0 - ((hue / 60.0) % 2.0 - 1.0).abs());
    let m = l - c / 2.0;
    let (r, g, bl) = match (hue / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let byte = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    format!("#{:02x}{:02x}{:02x}", byte(r), byte(g), byte(bl))
}

fn bounds(p: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for q in p {
        for k in 0..3 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An n × n grid in the plane z = x (so it faces neither view head-on), two triangles a cell.
    fn grid(n: usize) -> Mesh {
        let mut positions = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let x = i as f64 / (n - 1) as f64;
                positions.push([x, j as f64 / (n - 1) as f64, x]);
            }
        }
        let mut triangles = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
                triangles.push([a, b, d]);
                triangles.push([a, d, c]);
            }
        }
        let error = positions.iter().map(|p| p[0]).collect();
        let bone = positions.iter().map(|p| (p[1] > 0.5) as u32).collect();
        Mesh {
            positions,
            triangles,
            error,
            bone,
        }
    }

    #[test]
    fn draws_each_triangle_far_to_near() {
        let m = grid(4);
        let svg = view_svg(&m, View::Front, Colouring::Error, "front");
        assert_eq!(svg.matches("<polygon").count(), m.triangles.len());
        // depth = z = x: the far (left, low-error) triangles come first and are darkest
        let first = svg.find("fill=\"").unwrap();
        let last = svg.rfind("fill=\"").unwrap();
        let lum = |at: usize| {
            let hex = &svg[at + 7..at + 13];
            (0..3)
                .map(|k| u32::from_str_radix(&hex[2 * k..2 * k + 2], 16).unwrap())
                .sum::<u32>()
        };
        assert!(lum(first) < lum(last));
    }

    #[test]
    fn bones_get_distinct_colours() {
        let m = grid(4);
        let svg = view_svg(&m, View::Side, Colouring::Bone, "side");
        let colours: std::collections::HashSet<&str> = svg
            .match_indices("fill=\"#")
            .map(|(at, _)| &svg[at + 6..at + 13])
            .collect();
        assert_eq!(colours.len(), 2, "{colours:?}");
    }

    #[test]
    fn big_meshes_are_simplified_to_the_budget() {
        let m = grid(120); // 28 322 triangles
        let s = m.simplified(MAX_TRIANGLES);
        assert!(s.triangles.len() <= MAX_TRIANGLES, "{}", s.triangles.len());
        assert!(
            s.triangles.len() > MAX_TRIANGLES / 4,
            "{}",
            s.triangles.len()
        );
        let svg = view_svg(&s, View::Front, Colouring::Error, "front");
        assert!(svg.len() < 120 * MAX_TRIANGLES, "{} bytes", svg.len());
        // the clustered mesh still spans the whole grid
        let (lo, hi) = bounds(&s.positions);
        assert!(lo[0] < 0.02 && hi[0] > 0.98 && lo[1] < 0.02 && hi[1] > 0.98);
        assert_eq!(grid(10).simplified(MAX_TRIANGLES), grid(10));
    }
}
