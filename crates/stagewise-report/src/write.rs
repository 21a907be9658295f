//! Writing the report: every file is written whole or not at all (a temporary file renamed
//! into place).

use crate::item::{html_escape, Item};
use crate::plot::{self, Figure};
use crate::ReportError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary file in the same folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes).map_err(|e| ReportError::Io(tmp.clone(), e))?;
    std::fs::rename(&tmp, path).map_err(|e| ReportError::Io(path.to_path_buf(), e))
}

fn figure_stem(item: &Item, fig: &Figure) -> String {
    if fig.suffix.is_empty() {
        item.slug()
    } else {
        format!("{}-{}", item.slug(), fig.suffix)
    }
}

fn figure_csv(fig: &Figure) -> String {
    let mut s = String::from("panel,series,x,y,lower\n");
    for p in &fig.panels {
        for ser in &p.series {
            for (k, (x, y)) in ser.points.iter().enumerate() {
                let lower = ser
                    .lower
                    .as_ref()
                    .map(|l| format!("{:e}", l[k]))
                    .unwrap_or_default();
                let _ = writeln!(s, "\"{}\",\"{}\",{x:e},{y:e},{lower}", p.title, ser.name);
            }
        }
    }
    s
}

/// Writes one item's CSV, JSON, SVG and PNG files; returns the figure file stems.
pub fn write_item(dir: &Path, item: &Item) -> Result<Vec<String>, ReportError> {
    let slug = item.slug();
    for t in &item.tables {
        let name = if t.name.is_empty() {
            format!("{slug}.csv")
        } else {
            format!("{slug}-{}.csv", t.name)
        };
        write_atomic(&dir.join(name), t.csv().as_bytes())?;
    }
    let json = serde_json::to_string_pretty(item).map_err(|e| ReportError::Plot(e.to_string()))?;
    write_atomic(&dir.join(format!("{slug}.json")), json.as_bytes())?;
    let mut stems = Vec::new();
    for fig in &item.figures {
        let stem = figure_stem(item, fig);
        write_atomic(
            &dir.join(format!("{stem}-data.csv")),
            figure_csv(fig).as_bytes(),
        )?;
        write_atomic(
            &dir.join(format!("{stem}.svg")),
            plot::to_svg(fig)?.as_bytes(),
        )?;
        let tmp: PathBuf = dir.join(format!("{stem}.tmp.png"));
        plot::to_png(fig, &tmp)?;
        std::fs::rename(&tmp, dir.join(format!("{stem}.png")))
            .map_err(|e| ReportError::Io(dir.join(format!("{stem}.png")), e))?;
        stems.push(stem);
    }
    Ok(stems)
}

/// `report.md` and the self-contained `report.html` (figures inlined as SVG).
pub fn write_report(dir: &Path, items: &[Item], header: &[String]) -> Result<(), ReportError> {
    let mut md = String::from("# stagewise reproduce: the paper's tables and figures\n\n");
    let mut html = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>stagewise reproduce</title>\n<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #999;padding:2px 8px;text-align:right}th{background:#eee}svg{max-width:100%;height:auto}.settings{color:#444;font-size:90%}</style></head><body>\n<h1>stagewise reproduce: the paper's tables and figures</h1>\n",
    );
    for h in header {
        let _ = writeln!(md, "{h}  ");
        let _ = writeln!(html, "<p>{}</p>", html_escape(h));
    }
    md.push('\n');
    for item in items {
        let _ = writeln!(md, "## `{}`: {}\n", item.id, item.title);
        let _ = writeln!(
            html,
            "<h2 id=\"{}\"><code>{}</code>: {}</h2>",
            item.slug(),
            item.id,
            html_escape(&item.title)
        );
        md.push_str("Settings:\n\n");
        html.push_str("<ul class=\"settings\">");
        for s in &item.settings {
            let _ = writeln!(md, "- {s}");
            let _ = write!(html, "<li>{}</li>", html_escape(s));
        }
        html.push_str("</ul>\n");
        md.push('\n');
        for t in &item.tables {
            md.push_str(&t.markdown());
            md.push('\n');
            html.push_str(&t.html());
        }
        for fig in &item.figures {
            let stem = figure_stem(item, fig);
            let _ = writeln!(
                md,
                "![{}]({stem}.png) ([svg]({stem}.svg), [data]({stem}-data.csv))\n",
                item.id
            );
            html.push_str(&plot::to_svg(fig)?);
            html.push('\n');
        }
        let _ = writeln!(
            md,
            "**Paper:** {}\n\n**Agreement:** {}\n",
            item.paper, item.agreement
        );
        let _ = writeln!(
            html,
            "<p><b>Paper:</b> {}</p><p><b>Agreement:</b> {}</p>",
            html_escape(&item.paper),
            html_escape(&item.agreement)
        );
    }
    html.push_str("</body></html>\n");
    write_atomic(&dir.join("report.md"), md.as_bytes())?;
    write_atomic(&dir.join("report.html"), html.as_bytes())
}
