//! The report's chart kit: inline SVG line charts and heat maps, axis ticks, the palette and
//! XML escaping (nothing fetched from elsewhere).

use std::fmt::Write as _;

/// 20 distinguishable colours (Tableau 20 reordered so neighbours in the list differ).
pub(super) const PALETTE: [&str; 20] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
    "#bcbd22", "#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
    "#f7b6d2", "#c7c7c7", "#dbdb8d", "#9edae5",
];

/// The i-th categorical colour: the palette, then golden-angle hues (so more than 20 states
/// still get distinct colours).
pub(super) fn colour(i: usize) -> String {
    match PALETTE.get(i) {
        Some(c) => (*c).to_string(),
        None => format!(
            "hsl({:.0},{}%,{}%)",
            (i as f64 * 137.508) % 360.0,
            if i.is_multiple_of(2) { 60 } else { 45 },
            if (i / 2).is_multiple_of(2) { 40 } else { 62 }
        ),
    }
}

/// Escapes text for HTML and SVG.
pub(super) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// About `n` round tick values covering [lo, hi].
pub(super) fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() * step;
    let mut out = Vec::new();
    let mut v = first;
    while v <= hi + step * 1e-9 {
        out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        v += step;
    }
    out
}

pub(super) fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a >= 1e5 {
        format!("{v:.3e}")
    } else if a >= 10.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Tick labels with as many decimals as their spacing needs (so 11.5, 12, 12.5 stay distinct).
pub(super) fn tick_labels(ts: &[f64]) -> Vec<String> {
    let step = ts
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let decimals = if step.is_finite() && step > 0.0 {
        (-step.log10().floor()).clamp(0.0, 6.0) as usize
    } else {
        0
    };
    ts.iter()
        .map(|&v| {
            if v.abs() >= 1e5 {
                format!("{v:.3e}")
            } else {
                format!("{v:.decimals$}")
            }
        })
        .collect()
}

/// A line chart of y against x (points joined), with axes, ticks and a title.
pub(super) fn line_chart(
    title: &str,
    x_label: &str,
    series: &[(f64, f64)],
    colour: &str,
) -> String {
    let (w, h) = (460.0, 240.0);
    let (left, right, top, bottom) = (70.0, 15.0, 28.0, 40.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" role="img"><title>{t}</title><text x="{cx}" y="18" class="ct">{t}</text>"#,
        t = esc(title),
        cx = w / 2.0
    );
    let finite: Vec<(f64, f64)> = series
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if finite.is_empty() {
        s.push_str("</svg>");
        return s;
    }
    let (x0, x1, y0, y1) = padded_range(&finite);
    let plot = PlotArea {
        w,
        h,
        left,
        right,
        top,
        bottom,
        x0,
        x1,
        y0,
        y1,
    };
    chart_axes(&mut s, &plot, x_label);
    chart_line(&mut s, &plot, &finite, colour);
    s.push_str("</svg>");
    s
}

/// The x and y ranges a line chart of the (finite, non-empty) `points` draws, as
/// `(x0, x1, y0, y1)`: x from its least to its greatest (at least 1 wide), y padded by 5%
/// each way (or by 5% of |y| and at least 1 when every y is the same).
fn padded_range(points: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        let pad = (y0.abs() * 0.05).max(1.0);
        y0 -= pad;
        y1 += pad;
    } else {
        let pad = (y1 - y0) * 0.05;
        y0 -= pad;
        y1 += pad;
    }
    (x0, x1, y0, y1)
}

/// Where a line chart draws: its size and margins in pixels and the data ranges it maps to
/// the plot between the margins.
#[derive(Clone, Copy)]
struct PlotArea {
    /// The chart's width.
    w: f64,
    /// The chart's height.
    h: f64,
    /// The left margin.
    left: f64,
    /// The right margin.
    right: f64,
    /// The top margin.
    top: f64,
    /// The bottom margin.
    bottom: f64,
    /// The x at the left edge of the plot.
    x0: f64,
    /// The x at its right edge.
    x1: f64,
    /// The y at its bottom edge.
    y0: f64,
    /// The y at its top edge.
    y1: f64,
}

impl PlotArea {
    /// The pixel column of `x`.
    fn px(&self, x: f64) -> f64 {
        let Self {
            w,
            left,
            right,
            x0,
            x1,
            ..
        } = *self;
        left + (x - x0) / (x1 - x0) * (w - left - right)
    }

    /// The pixel row of `y`.
    fn py(&self, y: f64) -> f64 {
        let Self {
            h,
            top,
            bottom,
            y0,
            y1,
            ..
        } = *self;
        h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom)
    }
}

/// Writes a line chart's frame, grid lines and ticks of both axes, and the x axis' label.
fn chart_axes(s: &mut String, plot: &PlotArea, x_label: &str) {
    let PlotArea {
        w,
        h,
        left,
        right,
        top,
        bottom,
        ..
    } = *plot;
    let _ = write!(
        s,
        r#"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" class="frame"/>"#,
        pw = w - left - right,
        ph = h - top - bottom
    );
    let yt = ticks(plot.y0, plot.y1, 5);
    for (&t, label) in yt.iter().zip(tick_labels(&yt)) {
        let y = plot.py(t);
        let _ = write!(
            s,
            r#"<line x1="{left}" x2="{x2}" y1="{y:.1}" y2="{y:.1}" class="grid"/><text x="{tx}" y="{ty:.1}" class="yt">{v}</text>"#,
            x2 = w - right,
            tx = left - 5.0,
            ty = y + 4.0,
            v = label
        );
    }
    let xt = ticks(plot.x0, plot.x1, 6);
    for (&t, label) in xt.iter().zip(tick_labels(&xt)) {
        let x = plot.px(t);
        let _ = write!(
            s,
            r#"<line x1="{x:.1}" x2="{x:.1}" y1="{yb}" y2="{yt}" class="tick"/><text x="{x:.1}" y="{ty}" class="xt">{v}</text>"#,
            yb = h - bottom,
            yt = h - bottom + 4.0,
            ty = h - bottom + 16.0,
            v = label
        );
    }
    let _ = write!(
        s,
        r#"<text x="{cx}" y="{y}" class="xl">{l}</text>"#,
        cx = left + (w - left - right) / 2.0,
        y = h - 6.0,
        l = esc(x_label)
    );
}

/// Writes the line through the `points` in `colour`, and a dot with its values on each point
/// when there are at most 60.
fn chart_line(s: &mut String, plot: &PlotArea, points: &[(f64, f64)], colour: &str) {
    let pts: Vec<String> = points
        .iter()
        .map(|&(x, y)| format!("{:.1},{:.1}", plot.px(x), plot.py(y)))
        .collect();
    let _ = write!(
        s,
        r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.8"/>"#,
        pts.join(" ")
    );
    if points.len() <= 60 {
        for &(x, y) in points {
            let _ = write!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="2.2" fill="{colour}"><title>{}: {}</title></circle>"#,
                plot.px(x),
                plot.py(y),
                fmt_tick(x),
                y
            );
        }
    }
}

/// White to dark blue.
pub(super) fn heat_colour(v: f64) -> String {
    let v = v.clamp(0.0, 1.0).sqrt();
    let lerp = |a: f64, b: f64| (a + (b - a) * v).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        lerp(247.0, 8.0),
        lerp(251.0, 48.0),
        lerp(255.0, 107.0)
    )
}

/// The transition matrix over the given states as a heat map (colour ∝ √π so small
/// off-diagonal mass stays visible).
pub(super) fn heat_map(pi: &[Vec<f64>], states: &[usize]) -> String {
    let n = states.len();
    let cell = if n <= 15 {
        28.0
    } else {
        (560.0 / n as f64).max(10.0)
    };
    let (left, top) = (44.0, 44.0);
    let (w, h) = (left + cell * n as f64 + 90.0, top + cell * n as f64 + 20.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" role="img"><title>transition matrix</title><text x="{left}" y="14" class="lt">to state →</text><text x="12" y="{ly}" class="lt" transform="rotate(-90 12 {ly})">from state →</text>"#,
        ly = top + cell * n as f64 / 2.0
    );
    for (i, &k) in states.iter().enumerate() {
        let c = left + cell * (i as f64 + 0.5);
        let _ = write!(
            s,
            r#"<text x="{c:.1}" y="{y}" class="xt">{k}</text><text x="{x}" y="{cy:.1}" class="yt">{k}</text>"#,
            y = top - 6.0,
            x = left - 5.0,
            cy = top + cell * (i as f64 + 0.5) + 4.0
        );
    }
    for (i, &j) in states.iter().enumerate() {
        for (col, &k) in states.iter().enumerate() {
            let v = pi.get(j).and_then(|r| r.get(k)).copied().unwrap_or(0.0);
            let _ = write!(
                s,
                r#"<rect x="{x:.1}" y="{y:.1}" width="{cell:.1}" height="{cell:.1}" fill="{f}"><title>π[{j}→{k}] = {v:.4}</title></rect>"#,
                x = left + cell * col as f64,
                y = top + cell * i as f64,
                f = heat_colour(v)
            );
            if cell >= 26.0 && v >= 0.005 {
                let _ = write!(
                    s,
                    r#"<text x="{x:.1}" y="{y:.1}" class="cell" fill="{tc}">{v:.2}</text>"#,
                    x = left + cell * (col as f64 + 0.5),
                    y = top + cell * (i as f64 + 0.5) + 3.5,
                    tc = if v > 0.3 { "#fff" } else { "#222" }
                );
            }
        }
    }
    // Colour bar.
    let bx = left + cell * n as f64 + 20.0;
    let bh = (cell * n as f64).max(60.0);
    for step in 0..50 {
        let v = 1.0 - step as f64 / 50.0;
        let _ = write!(
            s,
            r#"<rect x="{bx}" y="{y:.1}" width="14" height="{hh:.2}" fill="{f}"/>"#,
            y = top + bh * step as f64 / 50.0,
            hh = bh / 50.0 + 0.5,
            f = heat_colour(v)
        );
    }
    for v in [1.0f64, 0.5, 0.1, 0.0] {
        let y = top + bh * (1.0 - v.sqrt());
        let _ = write!(
            s,
            r#"<text x="{x}" y="{y:.1}" class="lt">{v}</text>"#,
            x = bx + 18.0,
            y = y + 4.0
        );
    }
    s.push_str("</svg>");
    s
}
