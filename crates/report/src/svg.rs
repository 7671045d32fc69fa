//! Minimal SVG charts for the report: line/point series with axes, ticks and legend, shaded bands,
//! equal-aspect maps, and a timeline of intervals.

use std::fmt::Write;

/// How a series is drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum Style {
    /// A polyline.
    Line,
    /// Dots of this radius, px.
    Points(f64),
    /// A filled band between the points' y and `upper`'s y (same x).
    Band(Vec<f64>),
    /// Closed polygons (each point list closed), outlined.
    Polygons(Vec<Vec<[f64; 2]>>),
    /// Segments between consecutive pairs of points.
    Segments,
}

/// One series of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// CSS colour.
    pub color: String,
    /// (x, y) points.
    pub points: Vec<[f64; 2]>,
    /// Drawing style.
    pub style: Style,
}

impl Series {
    /// A line series.
    pub fn line(name: &str, color: &str, points: Vec<[f64; 2]>) -> Self {
        Self {
            name: name.into(),
            color: color.into(),
            points,
            style: Style::Line,
        }
    }
    /// A point series.
    pub fn points(name: &str, color: &str, points: Vec<[f64; 2]>, radius: f64) -> Self {
        Self {
            name: name.into(),
            color: color.into(),
            points,
            style: Style::Points(radius),
        }
    }
}

/// A 2-D chart.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Series, drawn in order.
    pub series: Vec<Series>,
    /// Same scale on both axes (maps).
    pub equal_aspect: bool,
    /// Width, px.
    pub width: f64,
    /// Height, px.
    pub height: f64,
}

/// "Nice" tick positions covering [lo, hi].
pub fn ticks(lo: f64, hi: f64, want: usize) -> Vec<f64> {
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) || !lo.is_finite() || !hi.is_finite() {
        return vec![lo];
    }
    let raw = (hi - lo) / want.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// Escapes text for SVG/HTML.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl Chart {
    /// Renders the chart as an `<svg>` element.
    pub fn to_svg(&self) -> String {
        let (w, h) = (
            if self.width > 0.0 { self.width } else { 640.0 },
            if self.height > 0.0 { self.height } else { 360.0 },
        );
        let (ml, mr, mt, mb) = (64.0, 16.0, 28.0, 44.0);
        let mut all: Vec<[f64; 2]> = Vec::new();
        for s in &self.series {
            all.extend(s.points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()));
            if let Style::Band(up) = &s.style {
                all.extend(
                    s.points
                        .iter()
                        .zip(up)
                        .map(|(p, u)| [p[0], *u])
                        .filter(|p| p[1].is_finite()),
                );
            }
            if let Style::Polygons(polys) = &s.style {
                all.extend(polys.iter().flatten().copied());
            }
        }
        let (mut x0, mut x1, mut y0, mut y1) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for p in &all {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 - x0 < 1e-9 {
            x0 -= 0.5;
            x1 += 0.5;
        }
        if y1 - y0 < 1e-9 {
            y0 -= 0.5;
            y1 += 0.5;
        }
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        let pad = 0.03;
        let (dx, dy) = ((x1 - x0) * pad, (y1 - y0) * pad);
        (x0, x1, y0, y1) = (x0 - dx, x1 + dx, y0 - dy, y1 + dy);
        if self.equal_aspect {
            let scale = (pw / (x1 - x0)).min(ph / (y1 - y0));
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let (hx, hy) = (pw / scale / 2.0, ph / scale / 2.0);
            (x0, x1, y0, y1) = (cx - hx, cx + hx, cy - hy, cy + hy);
        }
        let sx = |x: f64| ml + (x - x0) / (x1 - x0) * pw;
        let sy = |y: f64| mt + ph - (y - y0) / (y1 - y0) * ph;
        let mut s = String::new();
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="{w}" height="{h}" font-family="sans-serif" font-size="11">"#
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="16" font-size="13" font-weight="bold">{}</text>"#,
            ml,
            escape(&self.title)
        );
        let _ = write!(
            s,
            r##"<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="#fafafa" stroke="#999"/>"##
        );
        for t in ticks(x0, x1, 6) {
            let x = sx(t);
            let _ = write!(
                s,
                r##"<line x1="{x:.1}" y1="{mt}" x2="{x:.1}" y2="{:.1}" stroke="#e4e4e4"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                mt + ph,
                mt + ph + 14.0,
                fmt_tick(t)
            );
        }
        for t in ticks(y0, y1, 5) {
            let y = sy(t);
            let _ = write!(
                s,
                r##"<line x1="{ml}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                ml + pw,
                ml - 4.0,
                y + 4.0,
                fmt_tick(t)
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            ml + pw / 2.0,
            h - 6.0,
            escape(&self.x_label)
        );
        let _ = write!(
            s,
            r#"<text transform="translate(14 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            mt + ph / 2.0,
            escape(&self.y_label)
        );
        let _ = write!(
            s,
            r#"<g clip-path="inset(0)"><svg x="{ml}" y="{mt}" width="{pw}" height="{ph}" viewBox="{ml} {mt} {pw} {ph}" overflow="hidden">"#
        );
        for ser in &self.series {
            let c = escape(&ser.color);
            match &ser.style {
                Style::Line => {
                    let mut d = String::new();
                    let mut pen = false;
                    for p in &ser.points {
                        if p[0].is_finite() && p[1].is_finite() {
                            let _ = write!(
                                d,
                                "{}{:.1} {:.1}",
                                if pen { " L" } else { " M" },
                                sx(p[0]),
                                sy(p[1])
                            );
                            pen = true;
                        } else {
                            pen = false;
                        }
                    }
                    let _ = write!(
                        s,
                        r#"<path d="{d}" fill="none" stroke="{c}" stroke-width="1.3"/>"#
                    );
                }
                Style::Points(r) => {
                    for p in ser.points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()) {
                        let _ = write!(
                            s,
                            r#"<circle cx="{:.1}" cy="{:.1}" r="{r}" fill="{c}"/>"#,
                            sx(p[0]),
                            sy(p[1])
                        );
                    }
                }
                Style::Band(upper) => {
                    let mut d = String::new();
                    for (i, p) in ser.points.iter().enumerate() {
                        let _ = write!(
                            d,
                            "{}{:.1} {:.1}",
                            if i == 0 { "M" } else { " L" },
                            sx(p[0]),
                            sy(p[1])
                        );
                    }
                    for (p, u) in ser.points.iter().zip(upper).rev() {
                        let _ = write!(d, " L{:.1} {:.1}", sx(p[0]), sy(*u));
                    }
                    let _ = write!(
                        s,
                        r#"<path d="{d} Z" fill="{c}" fill-opacity="0.25" stroke="none"/>"#
                    );
                }
                Style::Polygons(polys) => {
                    for poly in polys {
                        let pts: Vec<String> = poly
                            .iter()
                            .map(|p| format!("{:.1},{:.1}", sx(p[0]), sy(p[1])))
                            .collect();
                        let _ = write!(
                            s,
                            r#"<polygon points="{}" fill="{c}" fill-opacity="0.06" stroke="{c}" stroke-width="0.6"/>"#,
                            pts.join(" ")
                        );
                    }
                }
                Style::Segments => {
                    for pair in ser.points.chunks_exact(2) {
                        let _ = write!(
                            s,
                            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{c}" stroke-width="1"/>"#,
                            sx(pair[0][0]),
                            sy(pair[0][1]),
                            sx(pair[1][0]),
                            sy(pair[1][1])
                        );
                    }
                }
            }
        }
        s.push_str("</svg></g>");
        // Legend.
        let mut lx = ml + 8.0;
        for ser in self.series.iter().filter(|s| !s.name.is_empty()) {
            let _ = write!(
                s,
                r#"<rect x="{lx:.1}" y="{:.1}" width="10" height="10" fill="{}"/><text x="{:.1}" y="{:.1}">{}</text>"#,
                mt + 6.0,
                escape(&ser.color),
                lx + 14.0,
                mt + 15.0,
                escape(&ser.name)
            );
            lx += 24.0 + 6.5 * ser.name.chars().count() as f64;
        }
        s.push_str("</svg>");
        s
    }
}

/// A row of a timeline: named intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    /// Row label.
    pub name: String,
    /// (start, end) times, s.
    pub intervals: Vec<(f64, f64)>,
    /// CSS colour.
    pub color: String,
}

/// A timeline (Gantt) of lanes plus labelled instants.
pub fn timeline(title: &str, lanes: &[Lane], marks: &[(f64, String)], t0: f64, t1: f64) -> String {
    let (w, row, ml) = (900.0, 18.0, 150.0);
    let h = 40.0 + row * lanes.len() as f64 + 24.0 + if marks.is_empty() { 0.0 } else { 14.0 };
    let span = (t1 - t0).max(1e-6);
    let sx = |t: f64| ml + (t - t0) / span * (w - ml - 16.0);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="{w}" height="{h}" font-family="sans-serif" font-size="11"><text x="8" y="16" font-size="13" font-weight="bold">{}</text>"#,
        escape(title)
    );
    for (i, lane) in lanes.iter().enumerate() {
        let y = 28.0 + row * i as f64;
        let _ = write!(
            s,
            r#"<text x="8" y="{:.1}">{}</text>"#,
            y + 12.0,
            escape(&lane.name)
        );
        for &(a, b) in &lane.intervals {
            let _ = write!(
                s,
                r#"<rect x="{:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="{}"/>"#,
                sx(a),
                (sx(b) - sx(a)).max(1.0),
                row - 4.0,
                escape(&lane.color)
            );
        }
    }
    let axis_y = 28.0 + row * lanes.len() as f64 + 4.0;
    for t in ticks(t0, t1, 8) {
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="28" x2="{:.1}" y2="{axis_y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="middle">{} s</text>"##,
            sx(t),
            sx(t),
            sx(t),
            axis_y + 12.0,
            fmt_tick(t)
        );
    }
    for (t, label) in marks {
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="24" x2="{:.1}" y2="{axis_y:.1}" stroke="#c00" stroke-dasharray="3 2"/><text x="{:.1}" y="{:.1}" fill="#c00">{}</text>"##,
            sx(*t),
            sx(*t),
            sx(*t) + 2.0,
            axis_y + 26.0,
            escape(label)
        );
    }
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.37, 0.81, 6);
        assert!(t.first().unwrap() >= &-0.37 && t.last().unwrap() <= &0.81 && t.len() >= 4);
    }

    #[test]
    fn chart_draws_every_series_and_escapes_text() {
        let c = Chart {
            title: "a < b".into(),
            series: vec![
                Series::line("l", "red", vec![[0.0, 0.0], [1.0, 1.0]]),
                Series::points("p", "blue", vec![[0.5, 0.5]; 3], 2.0),
            ],
            ..Default::default()
        };
        let svg = c.to_svg();
        assert!(svg.contains("a &lt; b"));
        assert_eq!(svg.matches("<circle").count(), 3);
        assert_eq!(svg.matches("<path").count(), 1);
    }
}
