//! One reproduced table or figure, and how it is written.

use crate::plot::Figure;
use serde::Serialize;

/// A table: a header and rows of formatted cells.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Table {
    /// file-name suffix (empty for an item's main table)
    pub name: String,
    /// column headers
    pub columns: Vec<String>,
    /// rows
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with `columns`.
    pub fn new(name: &str, columns: &[&str]) -> Self {
        Self {
            name: name.into(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        }
    }
    /// Appends a row.
    pub fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }
    /// As CSV.
    pub fn csv(&self) -> String {
        let esc = |s: &str| {
            if s.contains([',', '"', '\n']) {
                format!("\"{}\"", s.replace('"', "\"\""))
            } else {
                s.to_string()
            }
        };
        let mut out = self
            .columns
            .iter()
            .map(|c| esc(c))
            .collect::<Vec<_>>()
            .join(",");
        out.push('\n');
        for r in &self.rows {
            out.push_str(&r.iter().map(|c| esc(c)).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    }
    /// As a markdown table.
    pub fn markdown(&self) -> String {
        let mut out = format!("| {} |\n", self.columns.join(" | "));
        out.push_str(&format!("|{}\n", "---|".repeat(self.columns.len())));
        for r in &self.rows {
            out.push_str(&format!("| {} |\n", r.join(" | ")));
        }
        out
    }
    /// As an HTML table.
    pub fn html(&self) -> String {
        let mut out = String::from("<table><tr>");
        for c in &self.columns {
            out.push_str(&format!("<th>{}</th>", html_escape(c)));
        }
        out.push_str("</tr>\n");
        for r in &self.rows {
            out.push_str("<tr>");
            for c in r {
                out.push_str(&format!("<td>{}</td>", html_escape(c)));
            }
            out.push_str("</tr>\n");
        }
        out.push_str("</table>\n");
        out
    }
}

pub(crate) fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A reproduced item of the paper.
#[derive(Debug, Clone, Serialize)]
pub struct Item {
    /// the paper's label, e.g. `tab:iterations`
    pub id: &'static str,
    /// what it shows
    pub title: String,
    /// settings used (method options, stopping rule, seeds)
    pub settings: Vec<String>,
    /// our tables
    pub tables: Vec<Table>,
    /// our figures
    pub figures: Vec<Figure>,
    /// what the paper states
    pub paper: String,
    /// one sentence on agreement, or the reason for a difference
    pub agreement: String,
}

impl Item {
    /// The file-name stem: the id with `:` replaced by `_`.
    pub fn slug(&self) -> String {
        self.id.replace(':', "_")
    }
}

/// Formats a number for a table: 7 significant digits.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:.6e}")
    } else {
        let digits = if a == 0.0 {
            6
        } else {
            (6 - a.log10().floor() as i32).max(0) as usize
        };
        format!("{v:.digits$}")
    }
}
