//! `segment --report`: one self-contained HTML file with inline SVG plots of a segmentation.
//!
//! Sections, each drawn only when its data is there: a summary (and the Hamming error when true
//! labels are given); states used and ln p(y) per sweep; the transition matrix of the reported
//! sample as a heat map over the states in use; a timeline per recording with a colour per
//! state, keyword occurrences above it and the true labels beneath it (each true label drawn in
//! the colour of the state the optimal one-to-one matching pairs it with, so agreement shows as
//! matching colours; unmatched true labels are hatched grey); and, from the chunker, the
//! description length per chunker sweep and a table of keywords with their durations.
//!
//! Nothing is fetched: no script, no stylesheet, no font from elsewhere.

use std::fmt::Write as _;
use std::io::Write;

use crate::chunk::{ChunkResult, Keyword};
use crate::frame::FrameIndex;
use crate::metrics::{Confusion, label_runs, max_weight_matching};
use crate::offline::evaluate::score_recordings;
use crate::offline::segment::Segmentation;

mod svg;
use svg::{colour, esc, heat_map, line_chart, tick_labels, ticks};

/// The chunker's part of the report (filled in by the pipeline that runs the chunker).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChunkerReport {
    /// Description length after each chunker sweep (restarts one after another), as
    /// (sweep number, L(d), L(dict)) in nats, the chunker's `TracePoint` unit.
    pub description_length: Vec<(usize, f64, f64)>,
    /// The keywords (unit motions) with every occurrence.
    pub keywords: Vec<KeywordReport>,
    /// Repetition bouts: (recording index, keyword id, count, start frame, end frame exclusive).
    pub bouts: Vec<(usize, u32, u32, FrameIndex, FrameIndex)>,
}

impl ChunkerReport {
    /// From the chunker's result (its trace, every restart in order) and the keywords extracted
    /// from it ([`crate::chunk::keywords::extract`]); keyword ids are their list indices.
    pub fn from_chunker(result: &ChunkResult, keywords: &[Keyword]) -> Self {
        Self {
            description_length: result
                .trace
                .iter()
                .enumerate()
                .map(|(i, t)| (i + 1, t.dl_doc, t.dl_dict))
                .collect(),
            keywords: keywords
                .iter()
                .map(|k| KeywordReport {
                    id: u64::from(k.id),
                    letters: k.letters.clone(),
                    occurrences: k
                        .occurrences
                        .iter()
                        .map(|o| (o.doc, o.word.start_frame, o.word.end_frame))
                        .collect(),
                })
                .collect(),
            bouts: Vec::new(),
        }
    }

    /// With the repetition bouts drawn as bars with their counts.
    pub fn with_bouts(mut self, bouts: &[crate::chunk::bouts::DocBout]) -> Self {
        self.bouts = bouts
            .iter()
            .map(|b| {
                let x = &b.bout;
                (b.doc, x.keyword, x.count, x.start_frame, x.end_frame)
            })
            .collect();
        self
    }
}

/// One keyword of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct KeywordReport {
    /// The keyword's id.
    pub id: u64,
    /// Its letters (state labels, repeats removed).
    pub letters: Vec<u32>,
    /// (recording index, start frame, end frame exclusive) of each occurrence.
    pub occurrences: Vec<(usize, FrameIndex, FrameIndex)>,
}

/// What the report draws.
#[derive(Debug, Clone)]
pub struct ReportInput<'a> {
    /// The page's title.
    pub title: String,
    /// The segmentation (trace, reported sample, labels).
    pub segmentation: &'a Segmentation,
    /// True labels per recording (same order as the segmentation's), where known.
    pub truth: Vec<Option<Vec<i64>>>,
    /// Frames per second, for time axes in seconds (frames otherwise).
    pub frame_rate_hz: Option<f64>,
    /// The chunker's sweeps and keywords, when it ran.
    pub chunker: Option<ChunkerReport>,
}

/// Colours: each state in use gets a palette entry in order; each true label the colour of its
/// matched state (or `None`, drawn hatched).
struct Colours {
    state: Vec<String>,
    truth: Vec<(i64, Option<String>)>,
}

impl Colours {
    fn new(seg: &Segmentation, truth: &[Option<Vec<i64>>]) -> Self {
        let l = seg.model.truncation;
        let mut state = vec!["#000000".to_string(); l];
        for (i, &k) in seg.model.states_used.iter().enumerate() {
            if k < l {
                state[k] = colour(i);
            }
        }
        let (mut t_all, mut p_all) = (Vec::new(), Vec::new());
        for (t, z) in truth.iter().zip(&seg.labels) {
            if let Some(t) = t {
                t_all.extend_from_slice(t);
                p_all.extend(z.iter().map(|&s| i64::from(s)));
            }
        }
        let mut truth_colours = Vec::new();
        if !t_all.is_empty() {
            let c = Confusion::new(&t_all, &p_all);
            let m = max_weight_matching(&c.counts);
            for (i, &label) in c.truth_labels.iter().enumerate() {
                let colour = m[i]
                    .filter(|&j| c.counts[i][j] > 0)
                    .and_then(|j| usize::try_from(c.pred_labels[j]).ok())
                    .and_then(|k| state.get(k).cloned());
                truth_colours.push((label, colour));
            }
        }
        Self {
            state,
            truth: truth_colours,
        }
    }

    fn of_truth(&self, label: i64) -> Option<&str> {
        self.truth
            .iter()
            .find(|(l, _)| *l == label)
            .and_then(|(_, c)| c.as_deref())
    }

    fn of_state(&self, k: usize) -> &str {
        self.state.get(k).map_or("#000", String::as_str)
    }
}

/// One recording's timeline: keyword occurrences, the states, the true labels.
fn timeline(
    name: &str,
    z: &[u32],
    truth: Option<&[i64]>,
    occurrences: &[(u64, FrameIndex, FrameIndex)],
    bouts: &[(u32, u32, FrameIndex, FrameIndex)],
    colours: &Colours,
    rate: Option<f64>,
    max_frames: usize,
) -> String {
    let (left, right) = (10.0, 48.0);
    let width = 1000.0;
    let scale = (width - left - right) / max_frames.max(1) as f64;
    let bout_h = if bouts.is_empty() { 0.0 } else { 22.0 };
    let kw_h = if occurrences.is_empty() { 0.0 } else { 22.0 };
    let row_h = 26.0;
    let top = 4.0 + bout_h + kw_h;
    let truth_top = top + row_h + 4.0;
    let axis_y = truth_top + if truth.is_some() { row_h + 4.0 } else { 0.0 };
    let h = axis_y + 24.0;
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h}" viewBox="0 0 {width} {h}" role="img"><title>{n}</title>"#,
        n = esc(name)
    );
    for &(id, count, a, b) in bouts {
        let x = left + a as f64 * scale;
        let ww = ((b - a) as f64 * scale).max(1.0);
        let _ = write!(
            s,
            r##"<g><title>bout of keyword {id} x {count}: frames {a}-{b}</title><rect x="{x:.1}" y="6" width="{ww:.1}" height="12" rx="3" class="bout"/><text x="{tx:.1}" y="16" class="kwt">{id} x{count}</text></g>"##,
            tx = x + ww / 2.0
        );
    }
    for &(id, a, b) in occurrences {
        let x = left + a as f64 * scale;
        let ww = ((b - a) as f64 * scale).max(1.0);
        let _ = write!(
            s,
            r##"<g><title>keyword {id}: frames {a}-{b}</title><rect x="{x:.1}" y="{y}" width="{ww:.1}" height="12" rx="3" class="kw"/><text x="{tx:.1}" y="{ty}" class="kwt">{id}</text></g>"##,
            y = 6.0 + bout_h,
            ty = 16.0 + bout_h,
            tx = x + ww / 2.0
        );
    }
    for (a, b, k) in label_runs(z) {
        let fill = colours.of_state(k as usize);
        let _ = write!(
            s,
            r#"<rect x="{x:.2}" y="{top}" width="{ww:.2}" height="{row_h}" fill="{fill}"><title>state {k}: frames {a}-{b}</title></rect>"#,
            x = left + a as f64 * scale,
            ww = (b - a) as f64 * scale
        );
    }
    if let Some(t) = truth {
        for (a, b, label) in label_runs(t) {
            let fill = colours
                .of_truth(label)
                .map_or_else(|| "url(#hatch)".to_string(), str::to_string);
            let _ = write!(
                s,
                r#"<rect x="{x:.2}" y="{truth_top}" width="{ww:.2}" height="{row_h}" fill="{fill}"><title>true label {label}: frames {a}-{b}</title></rect>"#,
                x = left + a as f64 * scale,
                ww = (b - a) as f64 * scale
            );
            if (b - a) as f64 * scale > 24.0 {
                let _ = write!(
                    s,
                    r#"<text x="{x:.1}" y="{y}" class="tl">{label}</text>"#,
                    x = left + (a + b) as f64 * scale / 2.0,
                    y = truth_top + row_h / 2.0 + 4.0
                );
            }
        }
    }
    let n = z.len();
    let _ = write!(
        s,
        r#"<line x1="{left}" x2="{x2:.1}" y1="{axis_y}" y2="{axis_y}" class="tick"/>"#,
        x2 = left + n as f64 * scale
    );
    let (unit_scale, unit) = match rate {
        Some(r) if r > 0.0 => (1.0 / r, "s"),
        _ => (1.0, "frames"),
    };
    let ts = ticks(0.0, n as f64 * unit_scale, 10);
    for (&t, label) in ts.iter().zip(tick_labels(&ts)) {
        let x = left + t / unit_scale * scale;
        let _ = write!(
            s,
            r#"<line x1="{x:.1}" x2="{x:.1}" y1="{axis_y}" y2="{y2}" class="tick"/><text x="{x:.1}" y="{ty}" class="xt">{v}</text>"#,
            y2 = axis_y + 4.0,
            ty = axis_y + 16.0,
            v = label
        );
    }
    let _ = write!(
        s,
        r#"<text x="{x:.1}" y="{y}" class="lt">{unit}</text>"#,
        x = left + n as f64 * scale + 8.0,
        y = axis_y + 4.0
    );
    s.push_str("</svg>");
    s
}

const STYLE: &str = "body{font:14px/1.4 system-ui,-apple-system,'Segoe UI',sans-serif;margin:24px;color:#222;max-width:1060px}\
h1{font-size:22px;margin:0 0 4px}h2{font-size:17px;margin:26px 0 8px;border-bottom:1px solid #ddd;padding-bottom:3px}\
h3{font-size:14px;margin:12px 0 2px;font-weight:600}\
table{border-collapse:collapse;font-variant-numeric:tabular-nums}td,th{padding:3px 10px;border-bottom:1px solid #eee;text-align:right}\
th{background:#f5f5f5}td.l,th.l{text-align:left}.row{display:flex;flex-wrap:wrap;gap:16px}\
.ct{font-size:13px;font-weight:600;text-anchor:middle}.xt{font-size:10px;text-anchor:middle;fill:#444}\
.yt{font-size:10px;text-anchor:end;fill:#444}.xl{font-size:11px;text-anchor:middle;fill:#444}.lt{font-size:11px;fill:#444}\
.cell{font-size:9px;text-anchor:middle}.tl{font-size:10px;text-anchor:middle;fill:#fff;font-weight:600;paint-order:stroke;stroke:rgba(0,0,0,.55);stroke-width:2px}\
.frame{fill:none;stroke:#bbb}.grid{stroke:#eee}.tick{stroke:#888}.kw{fill:#333}.bout{fill:#2563eb}.kwt{font-size:9px;fill:#fff;text-anchor:middle}\
.legend span{display:inline-block;margin:0 10px 4px 0;font-size:12px}.legend i{display:inline-block;width:12px;height:12px;margin-right:4px;vertical-align:-1px}\
.muted{color:#666}";

/// Writes the report.
pub fn write_report(input: &ReportInput<'_>, w: &mut impl Write) -> std::io::Result<()> {
    let seg = input.segmentation;
    let colours = Colours::new(seg, &input.truth);
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>{STYLE}</style></head><body>\
         <svg width=\"0\" height=\"0\" style=\"position:absolute\"><defs><pattern id=\"hatch\" width=\"6\" height=\"6\" patternUnits=\"userSpaceOnUse\" patternTransform=\"rotate(45)\"><rect width=\"6\" height=\"6\" fill=\"#ddd\"/><line x1=\"0\" y1=\"0\" x2=\"0\" y2=\"6\" stroke=\"#999\" stroke-width=\"2\"/></pattern></defs></svg>\
         <h1>{t}</h1>",
        t = esc(&input.title)
    );

    summary(&mut h, input);
    sampler_trace(&mut h, input);
    chunker_trace(&mut h, input);
    transition_matrix(&mut h, input);
    timelines(&mut h, input, &colours);
    keyword_table(&mut h, input, &colours);
    h.push_str("</body></html>\n");
    w.write_all(h.as_bytes())
}

/// The summary line and, with true labels, the Hamming table.
fn summary(h: &mut String, input: &ReportInput<'_>) {
    let seg = input.segmentation;
    let frames: usize = seg.recordings.iter().map(|r| r.frames).sum();
    let kind = serde_json::to_value(seg.kind)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default();
    let _ = write!(
        h,
        "<p class=\"muted\">model <b>{kind}</b> · {n} recording(s), {frames} frames · {di} → {do_} dims ({ev:.1}% variance) · \
         {used} states used of {l} · reported sweep {best} of {sweeps} · seed {seed} · {ms:.1} ms/sweep</p>",
        n = seg.recordings.len(),
        di = seg.reduction.dims_in,
        do_ = seg.reduction.dims_out,
        ev = 100.0 * seg.reduction.explained_total,
        used = seg.model.states_used.len(),
        l = seg.model.truncation,
        best = seg.best_sweep,
        sweeps = seg.trace.len(),
        seed = seg.seed,
        ms = 1e3 * seg.seconds_per_sweep
    );
    let names: Vec<&str> = seg.recordings.iter().map(|r| r.name.as_str()).collect();
    if let Some(report) = score_recordings(&names, &input.truth, &seg.labels) {
        h.push_str("<table><tr><th class=\"l\">recording</th><th>frames</th><th>true labels</th><th>states</th><th>Hamming</th><th>many-to-one</th></tr>");
        let rows = report
            .per_file
            .iter()
            .map(|f| (f.name.as_str(), &f.score))
            .chain(std::iter::once(("all (one matching)", &report.pooled)));
        for (name, s) in rows {
            let _ = write!(
                h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td></tr>",
                esc(name),
                s.frames,
                s.true_labels,
                s.pred_labels,
                s.hamming,
                s.many_to_one
            );
        }
        h.push_str("</table>");
    }
}

/// States used and ln p(y) per sweep (per iteration for Baum-Welch).
fn sampler_trace(h: &mut String, input: &ReportInput<'_>) {
    let seg = input.segmentation;
    let (trace_title, step_name) = match seg.kind {
        crate::config::ModelKind::MlHmm => ("Baum-Welch trace", "iteration"),
        _ => ("Sampler trace", "sweep"),
    };
    let _ = write!(h, "<h2>{trace_title}</h2><div class=\"row\">");
    let states: Vec<(f64, f64)> = seg
        .trace
        .iter()
        .map(|r| (r.sweep as f64, r.trace.states_used as f64))
        .collect();
    let ln_lik: Vec<(f64, f64)> = seg
        .trace
        .iter()
        .map(|r| (r.sweep as f64, r.trace.ln_lik))
        .collect();
    h.push_str(&line_chart("states used", step_name, &states, "#d62728"));
    h.push_str(&line_chart(
        "log-likelihood ln p(y)",
        step_name,
        &ln_lik,
        "#1f77b4",
    ));
    h.push_str("</div>");
}

/// The chunker's description length per sweep, when the run chunked.
fn chunker_trace(h: &mut String, input: &ReportInput<'_>) {
    if let Some(ch) = input
        .chunker
        .as_ref()
        .filter(|c| !c.description_length.is_empty())
    {
        h.push_str("<h2>Chunker: description length</h2><div class=\"row\">");
        let total: Vec<(f64, f64)> = ch
            .description_length
            .iter()
            .map(|&(s, c, d)| (s as f64, c + d))
            .collect();
        let corpus: Vec<(f64, f64)> = ch
            .description_length
            .iter()
            .map(|&(s, c, _)| (s as f64, c))
            .collect();
        let dict: Vec<(f64, f64)> = ch
            .description_length
            .iter()
            .map(|&(s, _, d)| (s as f64, d))
            .collect();
        h.push_str(&line_chart(
            "L(d) + L(dict), nats",
            "chunker sweep",
            &total,
            "#2ca02c",
        ));
        h.push_str(&line_chart(
            "corpus L(d), nats",
            "chunker sweep",
            &corpus,
            "#9467bd",
        ));
        h.push_str(&line_chart(
            "dictionary L(dict), nats",
            "chunker sweep",
            &dict,
            "#8c564b",
        ));
        h.push_str("</div>");
    }
}

/// The reported sample's π over the states in use.
fn transition_matrix(h: &mut String, input: &ReportInput<'_>) {
    let seg = input.segmentation;
    let _ = write!(
        h,
        "<h2>Transition matrix π of the reported sample</h2><p class=\"muted\">Rows and columns: the {} states in use; colour ∝ √π.</p>",
        seg.model.states_used.len()
    );
    h.push_str(&heat_map(&seg.model.pi, &seg.model.states_used));
}

/// One timeline per recording, with the legend of the states.
fn timelines(h: &mut String, input: &ReportInput<'_>, colours: &Colours) {
    let seg = input.segmentation;
    h.push_str("<h2>Timelines</h2><p class=\"muted\">");
    h.push_str(if input.truth.iter().any(Option::is_some) {
        "Top: inferred states; beneath: true labels, each in the colour of the state matched to it (hatched: no state matched)."
    } else {
        "Inferred states (give --truth-dir to draw the true labels beneath)."
    });
    if input
        .chunker
        .as_ref()
        .is_some_and(|c| !c.keywords.is_empty())
    {
        h.push_str(" Black bars above: keyword occurrences.");
    }
    if input.chunker.as_ref().is_some_and(|c| !c.bouts.is_empty()) {
        h.push_str(" Blue bars at the top: repetition bouts, keyword id x repetitions.");
    }
    h.push_str("</p><div class=\"legend\">");
    for &k in &seg.model.states_used {
        let _ = write!(
            h,
            "<span><i style=\"background:{}\"></i>{k}</span>",
            colours.of_state(k)
        );
    }
    h.push_str("</div>");
    let max_frames = seg.labels.iter().map(Vec::len).max().unwrap_or(1);
    for (i, (rec, z)) in seg.recordings.iter().zip(&seg.labels).enumerate() {
        let occ: Vec<(u64, FrameIndex, FrameIndex)> = input
            .chunker
            .iter()
            .flat_map(|c| &c.keywords)
            .flat_map(|k| {
                k.occurrences
                    .iter()
                    .filter(move |o| o.0 == i)
                    .map(move |o| (k.id, o.1, o.2))
            })
            .collect();
        let bouts: Vec<(u32, u32, FrameIndex, FrameIndex)> = input
            .chunker
            .iter()
            .flat_map(|c| &c.bouts)
            .filter(|b| b.0 == i)
            .map(|b| (b.1, b.2, b.3, b.4))
            .collect();
        let _ = write!(
            h,
            "<h3>{} <span class=\"muted\">({} frames)</span></h3>",
            esc(&rec.name),
            rec.frames
        );
        h.push_str(&timeline(
            &rec.name,
            z,
            input.truth.get(i).and_then(|t| t.as_deref()),
            &occ,
            &bouts,
            colours,
            input.frame_rate_hz,
            max_frames,
        ));
    }
}

/// The keywords with their occurrence durations.
fn keyword_table(h: &mut String, input: &ReportInput<'_>, colours: &Colours) {
    if let Some(ch) = input.chunker.as_ref().filter(|c| !c.keywords.is_empty()) {
        h.push_str("<h2>Keywords (unit motions)</h2><table><tr><th>id</th><th class=\"l\">letters</th><th>occurrences</th><th>shortest</th><th>mean</th><th>longest</th><th>shortest/longest</th></tr>");
        let unit = |frames: f64| match input.frame_rate_hz {
            Some(r) if r > 0.0 => format!("{:.2} s", frames / r),
            _ => format!("{frames:.0} frames"),
        };
        for k in &ch.keywords {
            let d: Vec<f64> = k.occurrences.iter().map(|o| (o.2 - o.1) as f64).collect();
            let (lo, hi) = d
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
            let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
            let letters: Vec<String> = k
                .letters
                .iter()
                .map(|&l| {
                    format!(
                        "<span style=\"color:{}\">■</span>{l}",
                        colours.of_state(l as usize)
                    )
                })
                .collect();
            let _ = write!(
                h,
                "<tr><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2}</td></tr>",
                k.id,
                letters.join(" "),
                d.len(),
                if d.is_empty() { "-".into() } else { unit(lo) },
                unit(mean),
                unit(hi),
                if hi > 0.0 { lo / hi } else { 0.0 }
            );
        }
        h.push_str("</table>");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::config::ModelKind;
    use crate::offline::segment::tests::{recordings, run};

    fn render(input: &ReportInput<'_>) -> String {
        let mut out = Vec::new();
        write_report(input, &mut out).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn sections_appear_when_their_data_is_there() {
        let (seg, _) = run(ModelKind::BayesHmm, 4);
        let (_, truth) = recordings();
        let bare = render(&ReportInput {
            title: "t <1>".into(),
            segmentation: &seg,
            truth: vec![None, None],
            frame_rate_hz: None,
            chunker: None,
        });
        assert!(bare.starts_with("<!DOCTYPE html>") && bare.contains("<title>t &lt;1&gt;</title>"));
        // Nothing is fetched from elsewhere.
        assert!(!bare.contains("src=") && !bare.contains("href=") && !bare.contains("@import"));
        assert_eq!(
            bare.matches("<h3>").count(),
            2,
            "one timeline per recording"
        );
        assert!(bare.contains("states used") && bare.contains("Transition matrix"));
        assert_eq!(
            bare.matches("<title>π[").count(),
            16,
            "4 x 4 heat-map cells"
        );
        for absent in [
            "Hamming",
            "<title>true label ",
            "Chunker",
            "Keywords",
            "keyword ",
            "<title>bout of",
            "repetition bouts",
        ] {
            assert!(!bare.contains(absent), "{absent} drawn without its data");
        }
        let chunker = ChunkerReport {
            description_length: vec![(1, 900.0, 120.0), (2, 850.0, 110.0)],
            keywords: vec![KeywordReport {
                id: 7,
                letters: vec![0, 2],
                occurrences: vec![(0, 10, 40), (1, 5, 25)],
            }],
            bouts: vec![(1, 7, 4, 5, 120)],
        };
        let full = render(&ReportInput {
            title: "t".into(),
            segmentation: &seg,
            truth: vec![Some(truth[..700].to_vec()), Some(truth[700..].to_vec())],
            frame_rate_hz: Some(10.0),
            chunker: Some(chunker),
        });
        assert!(full.contains("<th>Hamming</th>") && full.contains("all (one matching)"));
        assert!(full.contains("<title>true label "));
        assert!(full.contains("Chunker: description length") && full.contains("L(d) + L(dict)"));
        assert!(full.contains("<title>keyword 7: frames 10-40</title>"));
        assert!(full.contains("<title>keyword 7: frames 5-25</title>"));
        assert!(full.contains("<title>bout of keyword 7 x 4: frames 5-120</title>"));
        assert_eq!(
            full.matches("<title>bout of").count(),
            1,
            "in its recording only"
        );
        // Durations 30 and 20 frames at 10 fps.
        assert!(full.contains("<td>2.00 s</td><td>2.50 s</td><td>3.00 s</td><td>0.67</td>"));
        // Well recovered: every true label takes a state's colour (none hatched).
        assert!(!full.contains("fill=\"url(#hatch)\""));
    }

    #[test]
    fn chunker_sections_come_from_the_real_chunker() {
        let (seg, _) = run(ModelKind::MlHmm, 4);
        let ch = ChunkerReport::from_chunker(&seg.chunking.result, &seg.chunking.keywords);
        assert_eq!(ch.description_length.len(), seg.chunking.result.trace.len());
        assert!(!ch.description_length.is_empty());
        let html = render(&ReportInput {
            title: "t".into(),
            segmentation: &seg,
            truth: vec![None, None],
            frame_rate_hz: Some(10.0),
            chunker: Some(ch.clone()),
        });
        assert!(html.contains("Chunker: description length"));
        let n_occ: usize = ch.keywords.iter().map(|k| k.occurrences.len()).sum();
        assert_eq!(html.matches("<title>keyword ").count(), n_occ);
        assert_eq!(
            html.contains("Keywords (unit motions)"),
            !ch.keywords.is_empty()
        );
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 100.0, 5), [0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        // (1345 / 5 = 269) rounds up to steps of 500.
        let t = ticks(-12_345.0, -11_000.0, 5);
        assert_eq!(t, [-12_000.0, -11_500.0, -11_000.0]);
        assert!(t[0] >= -12_345.0 && *t.last().unwrap() <= -11_000.0);
        assert_eq!(ticks(3.0, 3.0, 5), [3.0]);
        assert_eq!(tick_labels(&[11.5, 12.0, 12.5]), ["11.5", "12.0", "12.5"]);
        assert_eq!(tick_labels(&[-12_000.0, -11_500.0]), ["-12000", "-11500"]);
        assert_eq!(tick_labels(&[0.02, 0.04]), ["0.02", "0.04"]);
    }

    #[test]
    fn escaping() {
        assert_eq!(esc("a<b & \"c\">"), "a&lt;b &amp; &quot;c&quot;&gt;");
    }
}
