//! The error–bandwidth curve of a bone search as SVG: error against B and against bit/s, on a
//! log error scale, with the target as a line and the chosen B marked.

use std::fmt::Write as _;

const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 260.0;
const LEFT: f64 = 64.0;
const RIGHT: f64 = 24.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 44.0;
const RMS_COLOUR: &str = "#26c";
const MAX_COLOUR: &str = "#e80";

/// One fit of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatePoint {
    pub bones: usize,
    pub bits_per_second: u64,
    pub rms: f64,
    pub max: f64,
    /// A fit of the whole animation: as a plain run with that B, or grown from one at B − 1
    /// (else a quick locating fit).
    pub whole: bool,
}

/// The horizontal axis of a plot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    Bones,
    BitsPerSecond,
}

/// One plot: the RMS and the largest distance of every fit against `axis` (fits of the whole
/// animation filled, quick ones hollow; the filled ones joined by a line), the bounds of
/// `target_rms` and `target_max` (model units) as dashed lines, and `chosen` (a B) marked.
pub fn rate_plot(
    points: &[RatePoint],
    target_rms: Option<f64>,
    target_max: Option<f64>,
    chosen: usize,
    axis: Axis,
) -> String {
    let x_of = |p: &RatePoint| match axis {
        Axis::Bones => p.bones as f64,
        Axis::BitsPerSecond => p.bits_per_second as f64,
    };
    let values = points
        .iter()
        .flat_map(|p| [p.rms, p.max])
        .chain(target_rms)
        .chain(target_max)
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo <= hi {
        (
            lo.log10().floor(),
            hi.log10().ceil().max(lo.log10().floor() + 1.0),
        )
    } else {
        (-3.0, 0.0)
    };
    // 5 % beyond the last point, so that it and its marker stay inside
    let x_max = 1.05 * points.iter().map(x_of).fold(1.0, f64::max);
    let (x0, x1) = (LEFT, WIDTH - RIGHT);
    let (y0, y1) = (HEIGHT - BOTTOM, TOP);
    let sx = |x: f64| x0 + (x1 - x0) * x / x_max;
    let sy = |v: f64| y0 + (y1 - y0) * (v.max(10f64.powf(lo)).log10() - lo) / (hi - lo);
    let (label, unit) = match axis {
        Axis::Bones => ("bones B", ""),
        Axis::BitsPerSecond => ("bit/s (12B numbers a frame, 64 bit, 24 fps)", ""),
    };
    let mut svg = format!(
        "<svg width=\"{WIDTH}\" height=\"{HEIGHT}\" role=\"img\" aria-label=\"error against {label}\">"
    );
    // axes, decades and x ticks
    let _ = write!(
        svg,
        "<line x1=\"{x0}\" y1=\"{y0}\" x2=\"{x1}\" y2=\"{y0}\" stroke=\"#444\"/>\
         <line x1=\"{x0}\" y1=\"{y0}\" x2=\"{x0}\" y2=\"{y1}\" stroke=\"#444\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{label}{unit}</text>",
        (x0 + x1) / 2.0,
        HEIGHT - 6.0
    );
    let mut d = lo;
    while d <= hi + 1e-9 {
        let y = sy(10f64.powf(d));
        let _ = write!(
            svg,
            "<line x1=\"{x0}\" y1=\"{y:.1}\" x2=\"{x1}\" y2=\"{y:.1}\" stroke=\"#eee\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">1e{d}</text>",
            x0 - 4.0,
            y + 4.0
        );
        d += 1.0;
    }
    for k in 0..=4 {
        // bones ticks at whole B, each label where its B is drawn
        let (x, text) = match axis {
            Axis::Bones => {
                let b = (x_max * k as f64 / 4.0).round();
                (b, format!("{b}"))
            }
            Axis::BitsPerSecond => {
                let x = x_max * k as f64 / 4.0;
                (x, format!("{x:.3e}"))
            }
        };
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{text}</text>",
            sx(x),
            y0 + 16.0
        );
    }
    // targets
    for (t, colour, name) in [
        (target_rms, RMS_COLOUR, "RMS target"),
        (target_max, MAX_COLOUR, "max-distance target"),
    ] {
        if let Some(t) = t.filter(|t| *t > 0.0) {
            let y = sy(t);
            let _ = write!(
                svg,
                "<line x1=\"{x0}\" y1=\"{y:.1}\" x2=\"{x1}\" y2=\"{y:.1}\" stroke=\"{colour}\" stroke-dasharray=\"6,4\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" style=\"fill:{colour}\">{name} {t:.3e}</text>",
                x1,
                y - 4.0
            );
        }
    }
    // the chosen B
    if let Some(c) = points.iter().find(|p| p.whole && p.bones == chosen) {
        let x = sx(x_of(c));
        let _ = write!(
            svg,
            "<line x1=\"{x:.1}\" y1=\"{y0}\" x2=\"{x:.1}\" y2=\"{y1}\" stroke=\"#c22\" stroke-width=\"1.5\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" style=\"fill:#c22\">chosen B = {chosen}</text>",
            x - 4.0,
            y1 + 10.0
        );
    }
    // the fits of the whole animation joined in B order, then every point
    let mut whole: Vec<&RatePoint> = points.iter().filter(|p| p.whole).collect();
    whole.sort_by_key(|p| p.bones);
    for (value, colour) in [
        (
            &(|p: &RatePoint| p.rms) as &dyn Fn(&RatePoint) -> f64,
            RMS_COLOUR,
        ),
        (&|p: &RatePoint| p.max, MAX_COLOUR),
    ] {
        let line: Vec<String> = whole
            .iter()
            .map(|p| format!("{:.1},{:.1}", sx(x_of(p)), sy(value(p))))
            .collect();
        let _ = write!(
            svg,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.2\" points=\"{}\"/>",
            line.join(" ")
        );
        for p in points {
            let fill = if p.whole { colour } else { "#fff" };
            let _ = write!(
                svg,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3.5\" fill=\"{fill}\" stroke=\"{colour}\"><title>B {}: {:.4e}{}</title></circle>",
                sx(x_of(p)),
                sy(value(p)),
                p.bones,
                value(p),
                if p.whole { "" } else { " (quick fit)" }
            );
        }
    }
    let _ = writeln!(
        svg,
        "<text x=\"{:.1}\" y=\"16\" style=\"fill:{RMS_COLOUR}\">● RMS</text>\
         <text x=\"{:.1}\" y=\"16\" style=\"fill:{MAX_COLOUR}\">● largest distance</text>\
         <text x=\"{:.1}\" y=\"16\">○ quick fit  ● whole animation</text></svg>",
        x0,
        x0 + 70.0,
        x0 + 210.0
    );
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points() -> Vec<RatePoint> {
        [
            (1, 0.5, 2.0, false),
            (4, 0.05, 0.3, true),
            (8, 0.01, 0.1, true),
        ]
        .iter()
        .map(|&(b, rms, max, whole)| RatePoint {
            bones: b,
            bits_per_second: 12 * 64 * 24 * b as u64,
            rms,
            max,
            whole,
        })
        .collect()
    }

    #[test]
    fn draws_every_point_the_target_and_the_choice() {
        let svg = rate_plot(&points(), Some(0.02), None, 8, Axis::Bones);
        // two markers (RMS, max) per fit
        assert_eq!(svg.matches("<circle").count(), 6);
        assert_eq!(svg.matches("(quick fit)").count(), 2);
        assert!(svg.contains("RMS target 2.000e-2"));
        assert!(!svg.contains("max-distance target"));
        assert!(svg.contains("chosen B = 8"));
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    }

    #[test]
    fn bone_ticks_stand_where_their_b_is_drawn() {
        // the axis runs 5 % past B = 8: the tick "8" is under the marker of B = 8, not past it
        let svg = rate_plot(&points(), Some(0.02), None, 8, Axis::Bones);
        let at = svg.find("<title>B 8:").unwrap();
        let head = &svg[..at];
        let c = head.rfind("cx=\"").unwrap();
        let cx = &head[c + 4..].split('"').next().unwrap();
        assert!(svg.contains(&format!("<text x=\"{cx}\" y=")), "{svg}");
    }

    #[test]
    fn smaller_errors_are_drawn_lower() {
        let svg = rate_plot(&points(), None, Some(0.2), 8, Axis::BitsPerSecond);
        let cy = |title: &str| -> f64 {
            let at = svg.find(title).unwrap();
            let head = &svg[..at];
            let c = head.rfind("cy=\"").unwrap();
            head[c + 4..].split('"').next().unwrap().parse().unwrap()
        };
        // SVG y grows downwards
        assert!(cy("B 1: 5.0000e-1") < cy("B 4: 5.0000e-2"));
        assert!(cy("B 4: 5.0000e-2") < cy("B 8: 1.0000e-2"));
        assert!(svg.contains("max-distance target 2.000e-1"));
    }
}
