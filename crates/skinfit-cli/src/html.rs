//! `--report-html`: one self-contained page (no scripts, no network) with the summary, the
//! error per frame, a histogram of the per-vertex error, the bandwidth and the options used.

use crate::mesh_view::{error_legend, view_svg, Colouring, Mesh, View, MAX_TRIANGLES};
use crate::rate_plot::{rate_plot, Axis, RatePoint};
use crate::report::Report;
use skinfit_core::metrics::ErrorReport;
use skinfit_core::search::Stage;
use std::fmt::Write as _;

const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 220.0;
const MARGIN: f64 = 48.0;

/// The page for one run. `detail` is the error of the written file per frame and per vertex;
/// `mesh` the rest mesh with that error and each vertex's dominant bone.
pub fn page(report: &Report, detail: &ErrorReport, mesh: &Mesh, options: &str) -> String {
    let mut h = String::new();
    let title = format!("skinfit report: {}", escape(&report.input));
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\n<style>\
         body{{font:14px/1.4 system-ui,sans-serif;margin:2em auto;max-width:{w}px;color:#222}}\
         table{{border-collapse:collapse}}td,th{{padding:2px 12px 2px 0;text-align:left}}\
         td.n{{text-align:right;font-variant-numeric:tabular-nums}}h2{{margin-top:1.6em}}\
         svg text{{font:11px system-ui,sans-serif;fill:#444}}pre{{background:#f4f4f4;padding:8px;white-space:pre-wrap}}\
         </style></head><body>\n<h1>{title}</h1>\n",
        w = WIDTH as usize + 40
    );
    summary_table(&mut h, report);
    skeleton_section(&mut h, report);
    search_section(&mut h, report);
    mesh_section(&mut h, mesh);
    let worst = argmax(&detail.frame_rms);
    let _ = write!(
        h,
        "<h2>Error per frame</h2>\n<p>The coordinate RMS (top) and the largest vertex distance (bottom) in \
         every frame of the written file, each on its own scale; the worst frame is {worst} (RMS {:.4e}).</p>\n",
        detail.frame_rms.get(worst).copied().unwrap_or(0.0)
    );
    h.push_str(&frame_plot(&detail.frame_rms, &detail.frame_max));
    let worst_v = argmax(&detail.vertex_rms);
    let _ = write!(
        h,
        "<h2>Error per vertex</h2>\n<p>How many vertices have each RMS distance over all frames; the worst \
         vertex is {worst_v} (RMS {:.4e}).</p>\n",
        detail.vertex_rms.get(worst_v).copied().unwrap_or(0.0)
    );
    h.push_str(&histogram(&detail.vertex_rms, 40));
    bandwidth(&mut h, report);
    let _ = write!(
        h,
        "<h2>Options</h2>\n<pre>{}</pre>\n</body></html>\n",
        escape(options)
    );
    h
}

/// `--skeleton`: each group's tree, joint by joint (its parent, the bone length from the
/// parent's joint, the rest joint).
fn skeleton_section(h: &mut String, r: &Report) {
    for g in &r.groups {
        let Some(sk) = &g.skeleton else { continue };
        let _ = write!(
            h,
            "<h2>Skeleton of {}</h2>\n<p>Root joint {}; {} pruned. Each joint hangs from its parent at a fixed \
             length; only rotations animate below the root.</p>\n<table>\n\
             <tr><th>joint</th><th>parent</th><th>bone length</th><th>rest position</th></tr>\n",
            escape(&g.name),
            sk.root,
            sk.pruned
        );
        for (b, (p, len)) in sk.parents.iter().zip(&sk.bone_lengths).enumerate() {
            let j = sk.joints[b];
            let _ = writeln!(
                h,
                "<tr><td class=\"n\">{b}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
                 <td class=\"n\">{:.4}, {:.4}, {:.4}</td></tr>",
                p.map_or("–".to_string(), |p| p.to_string()),
                len.map_or("–".to_string(), |l| format!("{l:.4}")),
                j[0],
                j[1],
                j[2]
            );
        }
        h.push_str("</table>\n");
    }
}

/// The error–bandwidth curve of each searched skeleton, against B and against bit/s.
fn search_section(h: &mut String, r: &Report) {
    let Some(s) = &r.search else { return };
    let _ = write!(
        h,
        "<h2>Error against bandwidth</h2>\n<p>Target {}: {} by the written file. Every fit the search made, in \
         each skeleton's fit space: fits of the whole animation (filled: what <code>--bones B</code> gives, or that \
         fit at B − 1 grown by one bone) and quick ones (hollow: on a vertex sample, locating B); the dashed \
         lines are the bounds, the red line the B written.</p>\n",
        escape(&s.target),
        if s.met { "met" } else { "<b>not met</b>" }
    );
    for sk in &s.skeletons {
        let points: Vec<RatePoint> = sk
            .curve
            .iter()
            .map(|c| RatePoint {
                bones: c.bones,
                bits_per_second: c.bits_per_second,
                rms: c.rms,
                max: c.max,
                whole: c.fit != Stage::Locate,
            })
            .collect();
        if s.skeletons.len() > 1 {
            let _ = writeln!(h, "<h3>{}</h3>", escape(&sk.name));
        }
        for axis in [Axis::Bones, Axis::BitsPerSecond] {
            h.push_str(&rate_plot(
                &points,
                s.rms_bound,
                s.max_distance_bound,
                sk.chosen,
                axis,
            ));
        }
    }
}

/// The rest mesh, front and side, by error and by dominant bone (none without triangles).
fn mesh_section(h: &mut String, mesh: &Mesh) {
    if mesh.triangles.is_empty() {
        return;
    }
    let m = mesh.simplified(MAX_TRIANGLES);
    let top = m.error.iter().copied().fold(0.0, f64::max);
    let _ = write!(
        h,
        "<h2>Where the error sits</h2>\n<p>The rest pose, orthographic, each triangle shaded by its corners' RMS \
         distance over all frames in the written file{}, then coloured by each vertex's dominant bone.</p>\n",
        if m.triangles.len() < mesh.triangles.len() {
            format!(" (simplified from {} to {} triangles)", mesh.triangles.len(), m.triangles.len())
        } else {
            String::new()
        }
    );
    for colouring in [Colouring::Error, Colouring::Bone] {
        h.push_str("<div>");
        for (view, name) in [(View::Front, "front"), (View::Side, "side")] {
            let what = match colouring {
                Colouring::Error => "error",
                Colouring::Bone => "dominant bone",
            };
            h.push_str(&view_svg(
                &m,
                view,
                colouring,
                &format!("{name}, by {what}"),
            ));
        }
        h.push_str("</div>\n");
        if colouring == Colouring::Error {
            h.push_str(&error_legend(top));
        }
    }
}

fn summary_table(h: &mut String, r: &Report) {
    let e = &r.error;
    let rows = [
        ("input → output", format!("{} → {}", r.input, r.output)),
        (
            "vertices × frames",
            format!("{} × {}", r.vertices, r.frames),
        ),
        (
            "bones, influences",
            format!("{}, {}", r.bones, r.max_influences),
        ),
        (
            "method",
            format!(
                "{} (init {}, {} bones), {} iterations",
                r.method, r.init, r.bone_model, r.iterations
            ),
        ),
        ("stopped", r.stopped_line()),
        (
            "time",
            format!("{:.2} s on {} threads", r.seconds, r.threads),
        ),
        ("ERMS", format!("{:.5}", e.erms)),
        ("DisPer", format!("{:.5} %", e.disper)),
        ("MaxAvgDist", format!("{:.6}", e.max_avg_dist)),
        ("max distance", format!("{:.6}", e.max)),
        (
            "RMS / diagonal",
            format!("{:.5} ‰ of {:.4}", e.erms_diag, e.diag),
        ),
        (
            "file size",
            format!("{} → {} bytes", r.bytes.input, r.bytes.output),
        ),
    ];
    h.push_str("<h2>Summary</h2>\n<table>\n");
    for (k, v) in rows {
        let _ = writeln!(h, "<tr><th>{k}</th><td>{}</td></tr>", escape(&v));
    }
    h.push_str("</table>\n");
    if !r.warnings.is_empty() {
        h.push_str("<ul>");
        for w in &r.warnings {
            let _ = write!(h, "<li>warning: {}</li>", escape(w));
        }
        h.push_str("</ul>\n");
    }
}

fn bandwidth(h: &mut String, r: &Report) {
    let b = &r.bandwidth;
    let max = b.mesh_bits_per_second.max(1) as f64;
    let bar = |label: &str, v: u64, colour: &str, y: f64| {
        let w = (WIDTH - 2.0 * MARGIN - 160.0) * v as f64 / max;
        format!(
            "<text x=\"0\" y=\"{ty}\">{label}</text><rect x=\"160\" y=\"{y}\" width=\"{w:.1}\" height=\"22\" fill=\"{colour}\"/>\
             <text x=\"{tx:.1}\" y=\"{ty}\">{v} bit/s</text>",
            ty = y + 15.0,
            tx = 166.0 + w
        )
    };
    let what = if r.groups.iter().any(|g| g.skeleton.is_some()) {
        "as a rig (7 for the root, 4 a joint below it)"
    } else {
        "as bone matrices (12B)"
    };
    let _ = write!(
        h,
        "<h2>Bandwidth at 24 fps, 64-bit numbers</h2>\n<p>{} numbers a frame as vertex positions (3N) against {} \
         {what}: {:.1}× less.</p>\n<svg width=\"{WIDTH}\" height=\"70\" role=\"img\">{}{}</svg>\n",
        b.mesh_floats_per_frame,
        b.skin_floats_per_frame,
        b.ratio,
        bar("vertex animation", b.mesh_bits_per_second, "#888", 4.0),
        bar("skinning", b.skin_bits_per_second, "#2a7", 36.0),
    );
}

/// Two panels over the frames, each on its own scale (the RMS is often a tenth of the
/// maximum): the coordinate RMS and the largest vertex distance, with the worst frame marked.
fn frame_plot(rms: &[f64], max: &[f64]) -> String {
    let mut out = series_plot(rms, "#26c", "RMS per frame");
    out.push_str(&series_plot(
        max,
        "#e80",
        "largest vertex distance per frame",
    ));
    out
}

/// One line chart of `values` over the frames, scaled to its own maximum, with a dashed
/// marker at that maximum.
fn series_plot(values: &[f64], colour: &str, label: &str) -> String {
    let top = plot_top(values);
    let n = values.len().max(2) - 1;
    let x = |i: usize| MARGIN + (WIDTH - 2.0 * MARGIN) * i as f64 / n as f64;
    let y = |v: f64| HEIGHT - MARGIN + (2.0 * MARGIN - HEIGHT) * v / top;
    let pts: Vec<String> = values
        .iter()
        .enumerate()
        .map(|(i, &v)| format!("{:.1},{:.1}", x(i), y(v)))
        .collect();
    let worst = argmax(values);
    let mut svg =
        format!("<svg width=\"{WIDTH}\" height=\"{HEIGHT}\" role=\"img\" aria-label=\"{label}\">");
    svg.push_str(&axes(top, values.len().saturating_sub(1), "frame"));
    let _ = write!(
        svg,
        "<line x1=\"{wx:.1}\" y1=\"{MARGIN}\" x2=\"{wx:.1}\" y2=\"{:.1}\" stroke=\"#999\" stroke-dasharray=\"3,3\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\">{label}; worst: frame {worst}</text>\
         <polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\" points=\"{}\"/></svg>",
        HEIGHT - MARGIN,
        MARGIN + 6.0,
        MARGIN - 8.0,
        pts.join(" "),
        wx = x(worst),
    );
    svg.push('\n');
    svg
}

/// A histogram of `values` in `bins` equal bins from 0 to the largest value.
fn histogram(values: &[f64], bins: usize) -> String {
    let top = plot_top(values);
    let mut counts = vec![0usize; bins];
    for &v in values {
        counts[((v / top * bins as f64) as usize).min(bins - 1)] += 1;
    }
    let highest = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let bw = (WIDTH - 2.0 * MARGIN) / bins as f64;
    let mut svg = format!("<svg width=\"{WIDTH}\" height=\"{HEIGHT}\" role=\"img\" aria-label=\"per-vertex error histogram\">");
    for (k, &c) in counts.iter().enumerate() {
        let hgt = (HEIGHT - 2.0 * MARGIN) * c as f64 / highest;
        let _ = write!(
            svg,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{hgt:.1}\" fill=\"#26c\"><title>{c} vertices</title></rect>",
            MARGIN + k as f64 * bw,
            HEIGHT - MARGIN - hgt,
            (bw - 1.0).max(0.5)
        );
    }
    let _ = writeln!(
        svg,
        "<text x=\"{MARGIN}\" y=\"{:.1}\">0</text><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{top:.3e} (vertex RMS)</text>\
         <text x=\"4\" y=\"{:.1}\">{} vertices</text></svg>",
        HEIGHT - MARGIN + 16.0,
        WIDTH - MARGIN,
        HEIGHT - MARGIN + 16.0,
        MARGIN - 8.0,
        highest as usize
    );
    svg
}

/// Axes with the value range on y and frames on x.
fn axes(top: f64, last: usize, xlabel: &str) -> String {
    let (l, r, t, b) = (MARGIN, WIDTH - MARGIN, MARGIN, HEIGHT - MARGIN);
    format!(
        "<line x1=\"{l}\" y1=\"{b}\" x2=\"{r}\" y2=\"{b}\" stroke=\"#444\"/><line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{b}\" stroke=\"#444\"/>\
         <text x=\"{l}\" y=\"{:.1}\">0</text><text x=\"{r}\" y=\"{:.1}\" text-anchor=\"end\">{last}</text>\
         <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{xlabel}</text>\
         <text x=\"{:.1}\" y=\"{t}\" text-anchor=\"end\">{top:.2e}</text><text x=\"{:.1}\" y=\"{b}\" text-anchor=\"end\">0</text>",
        b + 16.0,
        b + 16.0,
        (l + r) / 2.0,
        b + 30.0,
        l - 4.0,
        l - 4.0
    )
}

/// The top of a plot's value axis: the largest of `values`, above 0 even when all are 0.
fn plot_top(values: &[f64]) -> f64 {
    values
        .iter()
        .copied()
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE)
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (i, &x)| {
            if x > best.1 {
                (i, x)
            } else {
                best
            }
        })
        .0
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_vertex_once() {
        let values = [0.0, 0.1, 0.2, 0.2, 1.0];
        let svg = histogram(&values, 4);
        let total: usize = svg
            .match_indices("<title>")
            .map(|(i, _)| {
                svg[i + 7..]
                    .split(' ')
                    .next()
                    .unwrap()
                    .parse::<usize>()
                    .unwrap()
            })
            .sum();
        assert_eq!(total, values.len());
    }

    #[test]
    fn escapes_markup() {
        assert_eq!(escape("<a&b>"), "&lt;a&amp;b&gt;");
    }
}
