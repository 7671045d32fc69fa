//! The dive report: one self-contained HTML page (inline SVG plots, the mosaic preview embedded as a PNG
//! data URI, a few lines of inline script for zooming), built from plain data gathered by the caller.

use crate::svg::{Chart, Lane, Series, Style, escape, timeline};
use std::fmt::Write;

/// A trajectory in {W}: time, north, east, and optionally the σ of north and east.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Track {
    /// Legend name.
    pub name: String,
    /// CSS colour.
    pub color: String,
    /// (t, north, east).
    pub points: Vec<[f64; 3]>,
    /// Draw as dots (raw fixes) instead of a line.
    pub dots: bool,
}

/// Horizontal error of an estimate against truth over time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ErrorSeries {
    /// Legend name.
    pub name: String,
    /// CSS colour.
    pub color: String,
    /// (t, north error, 3σ north).
    pub north: Vec<[f64; 3]>,
    /// (t, east error, 3σ east).
    pub east: Vec<[f64; 3]>,
}

/// One row of a table.
pub type Row = Vec<String>;

/// A titled table.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Title.
    pub title: String,
    /// Header cells.
    pub header: Row,
    /// Body rows.
    pub rows: Vec<Row>,
}

/// The mosaic preview with its georeference.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Preview {
    /// PNG bytes.
    pub png: Vec<u8>,
    /// Width of the preview, px.
    pub width: u32,
    /// Ground size of one preview pixel, m.
    pub metres_per_pixel: f64,
}

/// Everything the report shows; empty parts are left out with a note.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReportData {
    /// Page title.
    pub title: String,
    /// Key figures, (name, value).
    pub summary: Vec<(String, String)>,
    /// Mission timeline lanes (behaviours active, mode).
    pub lanes: Vec<Lane>,
    /// Instants on the timeline (events, alarms, abort).
    pub marks: Vec<(f64, String)>,
    /// Trajectories (USBL fixes, filtered, smoothed, truth).
    pub tracks: Vec<Track>,
    /// Errors against truth with their 3σ bands.
    pub errors: Vec<ErrorSeries>,
    /// Image footprints, each a polygon of [east, north].
    pub footprints: Vec<Vec<[f64; 2]>>,
    /// Pair graph: (centre i, centre j, is loop closure) with centres [east, north].
    pub pairs: Vec<([f64; 2], [f64; 2], bool)>,
    /// Mosaic preview.
    pub preview: Option<Preview>,
    /// Detected targets [east, north] and true ones.
    pub targets_found: Vec<[f64; 2]>,
    /// True targets [east, north].
    pub targets_true: Vec<[f64; 2]>,
    /// Tables: sensor rates, outliers, residual statistics, accuracy, mussels.
    pub tables: Vec<Table>,
}

/// Base64 of `bytes` (RFC 4648, padded).
pub fn base64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn table(t: &Table) -> String {
    let mut s = format!("<h3>{}</h3><table><tr>", escape(&t.title));
    for h in &t.header {
        let _ = write!(s, "<th>{}</th>", escape(h));
    }
    s.push_str("</tr>");
    for r in &t.rows {
        s.push_str("<tr>");
        for c in r {
            let _ = write!(s, "<td>{}</td>", escape(c));
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    s
}

const STYLE: &str = "body{font-family:sans-serif;margin:24px;max-width:1000px;color:#222}\
h1{font-size:22px}h2{font-size:17px;border-bottom:1px solid #ccc;margin-top:28px}h3{font-size:14px}\
table{border-collapse:collapse;font-size:12px;margin:6px 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f0f0f0}td:first-child{text-align:left}.note{color:#777;font-style:italic}\
#viewer{position:relative;overflow:hidden;border:1px solid #999;width:960px;height:540px;background:#222;cursor:grab}\
#viewer img{position:absolute;left:0;top:0;transform-origin:0 0;image-rendering:pixelated}\
#overlay{position:absolute;right:10px;bottom:10px;background:rgba(255,255,255,.85);padding:4px 8px;font-size:12px}";

/// Zoom with the wheel, pan by dragging; keeps the scale bar true to the zoom. Also records that every
/// image decoded, for the browser test.
const SCRIPT: &str = r#"(function(){
var errors=0;function err(){errors++;document.body.setAttribute('data-errors',String(errors));}
window.addEventListener('error',err,true);var ce=console.error;console.error=function(){err();ce.apply(console,arguments);};
document.body.setAttribute('data-errors','0');
var v=document.getElementById('viewer');
if(v){var img=v.querySelector('img'),bar=document.getElementById('bar'),lab=document.getElementById('barlabel');
var s=1,x=0,y=0,drag=null,mpp=parseFloat(v.dataset.mpp);
function nice(m){var p=Math.pow(10,Math.floor(Math.log10(m)));var f=[1,2,5,10];for(var i=0;i<f.length;i++){if(f[i]*p>=m)return f[i]*p;}return 10*p;}
function draw(){img.style.transform='translate('+x+'px,'+y+'px) scale('+s+')';var m=nice(mpp*100/s);bar.setAttribute('width',m/mpp*s);lab.textContent=(m>=1?m+' m':(m*100).toFixed(0)+' cm');}
function fit(){var w=img.naturalWidth||1,h=img.naturalHeight||1;s=Math.min(v.clientWidth/w,v.clientHeight/h);x=(v.clientWidth-w*s)/2;y=(v.clientHeight-h*s)/2;draw();}
v.addEventListener('wheel',function(e){e.preventDefault();var k=e.deltaY<0?1.25:0.8,r=v.getBoundingClientRect(),px=e.clientX-r.left,py=e.clientY-r.top;x=px-(px-x)*k;y=py-(py-y)*k;s*=k;draw();},{passive:false});
v.addEventListener('mousedown',function(e){drag=[e.clientX-x,e.clientY-y];});
window.addEventListener('mouseup',function(){drag=null;});
window.addEventListener('mousemove',function(e){if(drag){x=e.clientX-drag[0];y=e.clientY-drag[1];draw();}});
if(img.complete)fit();else img.addEventListener('load',fit);}
window.addEventListener('load',function(){var bad=[].filter.call(document.images,function(i){return !(i.complete&&i.naturalWidth>0);});
document.body.setAttribute('data-images',bad.length?'missing:'+bad.length:'ok');
document.body.setAttribute('data-plots',String(document.querySelectorAll('svg').length));});
})();"#;

/// Renders the report page.
pub fn render(d: &ReportData) -> String {
    let mut s = format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body><h1>{}</h1>",
        escape(&d.title),
        escape(&d.title)
    );
    s.push_str("<h2>Summary</h2><table>");
    for (k, v) in &d.summary {
        let _ = write!(s, "<tr><td>{}</td><td>{}</td></tr>", escape(k), escape(v));
    }
    s.push_str("</table>");

    s.push_str("<h2 id=\"timeline\">Mission timeline</h2>");
    if d.lanes.is_empty() {
        s.push_str("<p class=\"note\">This dive holds no mission channel (a prescribed survey).</p>");
    } else {
        let t0 = d
            .lanes
            .iter()
            .flat_map(|l| l.intervals.iter().map(|i| i.0))
            .fold(f64::INFINITY, f64::min);
        let t1 = d
            .lanes
            .iter()
            .flat_map(|l| l.intervals.iter().map(|i| i.1))
            .fold(f64::NEG_INFINITY, f64::max);
        s.push_str(&timeline("Behaviours and mode", &d.lanes, &d.marks, t0, t1));
    }

    s.push_str("<h2 id=\"trajectory\">Trajectory</h2>");
    let series = d
        .tracks
        .iter()
        .map(|t| {
            let pts = t.points.iter().map(|p| [p[2], p[1]]).collect();
            if t.dots {
                Series::points(&t.name, &t.color, pts, 1.6)
            } else {
                Series::line(&t.name, &t.color, pts)
            }
        })
        .collect();
    s.push_str(
        &Chart {
            title: "Plan view".into(),
            x_label: "east (m)".into(),
            y_label: "north (m)".into(),
            series,
            equal_aspect: true,
            width: 900.0,
            height: 520.0,
        }
        .to_svg(),
    );
    for (axis, pick) in [("north", 0usize), ("east", 1)] {
        let mut series = Vec::new();
        for e in &d.errors {
            let v = if pick == 0 { &e.north } else { &e.east };
            series.push(Series {
                name: format!("{} ±3σ", e.name),
                color: e.color.clone(),
                points: v.iter().map(|p| [p[0], -p[2]]).collect(),
                style: Style::Band(v.iter().map(|p| p[2]).collect()),
            });
            series.push(Series::line(
                "",
                &e.color,
                v.iter().map(|p| [p[0], p[1]]).collect(),
            ));
        }
        if !series.is_empty() {
            s.push_str(
                &Chart {
                    title: format!("Position error, {axis} (estimate − truth)"),
                    x_label: "time (s)".into(),
                    y_label: "error (m)".into(),
                    series,
                    width: 900.0,
                    height: 260.0,
                    ..Default::default()
                }
                .to_svg(),
            );
        }
    }
    if d.errors.is_empty() {
        s.push_str("<p class=\"note\">No truth in this dive: errors cannot be shown.</p>");
    }

    s.push_str("<h2 id=\"coverage\">Coverage and pair graph</h2>");
    let mut cov = vec![Series {
        name: format!("{} image footprints", d.footprints.len()),
        color: "#2a6".into(),
        points: vec![],
        style: Style::Polygons(d.footprints.clone()),
    }];
    for (loops, name, color) in [
        (false, "consecutive pairs", "#36c"),
        (true, "loop closures", "#d40"),
    ] {
        let pts: Vec<[f64; 2]> = d
            .pairs
            .iter()
            .filter(|p| p.2 == loops)
            .flat_map(|p| [p.0, p.1])
            .collect();
        let n = pts.len() / 2;
        cov.push(Series {
            name: format!("{n} {name}"),
            color: color.into(),
            points: pts,
            style: Style::Segments,
        });
    }
    s.push_str(
        &Chart {
            title: "Footprints and registered pairs".into(),
            x_label: "east (m)".into(),
            y_label: "north (m)".into(),
            series: cov,
            equal_aspect: true,
            width: 900.0,
            height: 520.0,
        }
        .to_svg(),
    );

    s.push_str("<h2 id=\"mosaic\">Mosaic</h2>");
    match &d.preview {
        Some(p) => {
            let _ = write!(
                s,
                "<p>Wheel to zoom, drag to pan. North is up.</p><div id=\"viewer\" data-mpp=\"{}\"><img alt=\"mosaic preview\" src=\"data:image/png;base64,{}\">\
                 <div id=\"overlay\"><svg width=\"210\" height=\"44\" font-size=\"11\" font-family=\"sans-serif\">\
                 <polygon points=\"190,4 184,20 196,20\" fill=\"#000\"/><text x=\"186\" y=\"34\">N</text>\
                 <rect id=\"bar\" x=\"4\" y=\"14\" width=\"100\" height=\"6\" fill=\"#000\"/><text id=\"barlabel\" x=\"4\" y=\"34\">scale</text></svg></div></div>",
                p.metres_per_pixel,
                base64(&p.png)
            );
        }
        None => s.push_str("<p class=\"note\">No mosaic in this dive yet (run `inspecsub mosaic`).</p>"),
    }

    if !d.targets_found.is_empty() || !d.targets_true.is_empty() {
        s.push_str("<h2 id=\"targets\">Zebra mussels</h2>");
        let mut series = vec![];
        if !d.targets_true.is_empty() {
            series.push(Series::points(
                &format!("{} placed", d.targets_true.len()),
                "#bbb",
                d.targets_true.clone(),
                3.0,
            ));
        }
        series.push(Series::points(
            &format!("{} found", d.targets_found.len()),
            "#c0c",
            d.targets_found.clone(),
            1.6,
        ));
        s.push_str(
            &Chart {
                title: "Mussels".into(),
                x_label: "east (m)".into(),
                y_label: "north (m)".into(),
                series,
                equal_aspect: true,
                width: 900.0,
                height: 480.0,
            }
            .to_svg(),
        );
    }

    s.push_str("<h2 id=\"tables\">Figures</h2>");
    for t in &d.tables {
        s.push_str(&table(t));
    }
    let _ = writeln!(s, "<script>{SCRIPT}</script></body></html>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"foob"), "Zm9vYg==");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn report_has_every_section_and_no_external_fetch() {
        let d = ReportData {
            title: "t".into(),
            tracks: vec![Track {
                name: "truth".into(),
                color: "#000".into(),
                points: vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]],
                dots: false,
            }],
            preview: Some(Preview {
                png: vec![1, 2, 3],
                width: 1,
                metres_per_pixel: 0.01,
            }),
            ..Default::default()
        };
        let html = render(&d);
        for id in ["timeline", "trajectory", "coverage", "mosaic", "tables"] {
            assert!(html.contains(&format!("id=\"{id}\"")), "{id}");
        }
        assert!(
            !html.contains("http://")
                || html.matches("http://").count()
                    == html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count()
        );
        assert!(!html.contains("https://"));
    }
}
