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
    /// As CSV (the csv crate: quoting as RFC 4180).
    pub fn csv(&self) -> String {
        let mut w = csv::Writer::from_writer(Vec::new());
        // writing to memory cannot fail
        let _ = w.write_record(&self.columns);
        for r in &self.rows {
            let _ = w.write_record(r);
        }
        String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
    }
    /// As a markdown table (`|` in a cell escaped).
    pub fn markdown(&self) -> String {
        let cell = |c: &String| c.replace('|', "\\|");
        let row = |r: &[String]| r.iter().map(cell).collect::<Vec<_>>().join(" | ");
        let mut out = format!("| {} |\n", row(&self.columns));
        out.push_str(&format!("|{}\n", "---|".repeat(self.columns.len())));
        for r in &self.rows {
            out.push_str(&format!("| {} |\n", row(r)));
        }
        out
    }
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

/// Formats a number for a table: at most 7 significant digits (the paper's precision),
/// without trailing zeros (`0.005`, not `0.005000000`; `58.32139`; `1.5e-8`).
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let trim = |s: String| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.6e}");
        let (m, e) = s.split_once('e').expect("exponent form");
        format!("{}e{e}", trim(m.to_string()))
    } else {
        let digits = if a == 0.0 {
            6
        } else {
            (6 - a.log10().floor() as i32).max(0) as usize
        };
        trim(format!("{v:.digits$}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference: the values written out by hand.
    #[test]
    fn numbers_print_their_significant_digits_only() {
        assert_eq!(num(0.005), "0.005");
        assert_eq!(num(58.321387), "58.32139");
        assert_eq!(num(106.062), "106.062");
        assert_eq!(num(1.5e-8), "1.5e-8");
        assert_eq!(num(3.0172e7), "3.0172e7");
        assert_eq!(num(-224.0154), "-224.0154");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(20.0), "20");
    }

    #[test]
    fn csv_quotes_what_needs_quoting() {
        let mut t = Table::new("", &["a", "b, c"]);
        t.row(vec!["1".into(), "say \"hi\"".into()]);
        assert_eq!(t.csv(), "a,\"b, c\"\n1,\"say \"\"hi\"\"\"\n");
        assert!(t.markdown().starts_with("| a | b, c |"));
    }
}
