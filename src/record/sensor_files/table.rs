//! The text tables IMU vendors export: a block of `key: value` metadata lines, one line of column
//! names, then one row per sample. The formats differ in separators and prefixes, not in shape.

use super::SensorFileError;
use std::path::Path;

pub struct Table<'a> {
    /// Metadata as written (`OutputRate` → `60Hz`), keys and values trimmed.
    pub meta: Vec<(String, String)>,
    pub columns: Vec<String>,
    /// Each row's line number (1-based, for errors) and its text: split only when read, so a
    /// file of a million rows takes little more memory than its text.
    pub rows: Vec<(usize, &'a str)>,
    sep: char,
}

impl<'a> Table<'a> {
    /// Splits `text` at `sep`. The column line is the first that starts with `first_column`;
    /// every line before it that holds a `:` is metadata (after `strip`ping a prefix such as
    /// `//`).
    pub fn parse(
        file: &Path,
        text: &'a str,
        sep: char,
        first_column: &str,
        strip: &str,
    ) -> Result<Table<'a>, SensorFileError> {
        let err = |what: String| SensorFileError::new(file, what);
        let mut lines = text.lines().enumerate();
        let mut meta = Vec::new();
        let columns = loop {
            let Some((_, line)) = lines.next() else {
                return Err(err(format!(
                    "no column line (one that starts with '{first_column}')"
                )));
            };
            let line = line.trim_start_matches('\u{feff}');
            if line.starts_with(first_column) {
                break line
                    .split(sep)
                    .map(|c| c.trim().to_owned())
                    .collect::<Vec<_>>();
            }
            let line = line.trim().strip_prefix(strip).unwrap_or(line).trim();
            if let Some((k, v)) = line.split_once(':') {
                let v = v.trim().trim_start_matches(sep).trim();
                meta.push((k.trim().to_owned(), v.to_owned()));
            }
        };
        let rows = lines
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| (i + 1, l))
            .collect();
        Ok(Table {
            meta,
            columns,
            rows,
            sep,
        })
    }

    /// A row's fields, trimmed.
    pub fn fields(&self, row: &'a str) -> Vec<&'a str> {
        row.split(self.sep).map(str::trim).collect()
    }

    /// Each row as its line number and fields, read as they are asked for.
    pub fn each_row(&self) -> impl Iterator<Item = (usize, Vec<&'a str>)> + '_ {
        self.rows
            .iter()
            .map(|&(line, text)| (line, self.fields(text)))
    }

    pub fn meta(&self, key: &str) -> Option<&str> {
        self.meta
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }

    /// The rate the metadata line `key` states, Hz.
    pub fn rate(&self, file: &Path, key: &str) -> Result<f64, SensorFileError> {
        let rate = self
            .meta(key)
            .ok_or_else(|| SensorFileError::new(file, format!("no '{key}' line in the header")))?;
        parse_rate(rate).ok_or_else(|| {
            SensorFileError::new(file, format!("{key} '{rate}' is not a rate in Hz"))
        })
    }

    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The indices of `names` if every one is there.
    pub fn columns_of<const N: usize>(&self, names: [&str; N]) -> Option<[usize; N]> {
        let found = names.map(|n| self.column(n));
        found
            .iter()
            .all(Option::is_some)
            .then(|| found.map(Option::unwrap))
    }
}

/// A row's fields as numbers, with the file, line and column named when one is not.
pub struct Row<'a> {
    pub file: &'a Path,
    pub line: usize,
    pub fields: &'a [&'a str],
    pub columns: &'a [String],
}

impl Row<'_> {
    pub fn text(&self, c: usize) -> &str {
        self.fields.get(c).copied().unwrap_or("")
    }

    pub fn f64(&self, c: usize) -> Result<f64, SensorFileError> {
        let s = self.text(c);
        // a field holds a comma only where the separator is not one: a decimal comma
        let parsed = s
            .parse::<f64>()
            .or_else(|e| s.replacen(',', ".", 1).parse().map_err(|_| e));
        match parsed {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(SensorFileError::new(
                self.file,
                format!(
                    "line {}, column {}: '{s}' is not a number",
                    self.line, self.columns[c]
                ),
            )),
        }
    }

    pub fn f32s<const N: usize>(&self, cols: [usize; N]) -> Result<[f32; N], SensorFileError> {
        let mut out = [0.0; N];
        for (o, c) in out.iter_mut().zip(cols) {
            *o = self.f64(c)? as f32;
        }
        Ok(out)
    }

    pub fn u64(&self, c: usize) -> Result<u64, SensorFileError> {
        let s = self.text(c);
        s.parse::<u64>().map_err(|_| {
            SensorFileError::new(
                self.file,
                format!(
                    "line {}, column {}: '{s}' is not a counter (a whole number)",
                    self.line, self.columns[c]
                ),
            )
        })
    }
}

/// A rate as vendors write it (`60Hz`, `100.0Hz`, `60 Hz`).
pub fn parse_rate(s: &str) -> Option<f64> {
    let v: f64 = s
        .trim()
        .trim_end_matches(|c: char| c.is_ascii_alphabetic())
        .trim()
        .parse()
        .ok()?;
    (v.is_finite() && v > 0.0).then_some(v)
}
