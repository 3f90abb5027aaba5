//! Tables as CSV, through the `csv` crate: every table emslev writes (sample exports,
//! analysis grids, studies, sweeps) goes through [`Table`], and a sweep's rows are read back
//! with [`read_rows`]. Numbers are written as Rust's `Display` gives them (the shortest text
//! that reads back to the same `f64`), so a table's bytes do not depend on the writer.

use std::fmt::{Display, Write as _};
use std::io::Write;

/// A CSV table being written: the header, then rows; one record per line, `\n` ends.
pub struct Table<W: Write> {
    w: csv::Writer<W>,
    field: String,
    columns: usize,
}

/// An error writing a table, as an I/O error.
fn io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        k => std::io::Error::other(format!("{k:?}")),
    }
}

impl<W: Write> Table<W> {
    /// A table with these columns; the header is written at once.
    pub fn new<S: AsRef<str>>(w: W, header: &[S]) -> std::io::Result<Self> {
        let mut t = Self::without_header(w, header.len());
        t.w.write_record(header.iter().map(|h| h.as_ref()))
            .map_err(io)?;
        Ok(t)
    }

    /// A table of `columns` columns whose header is already there (a resumed sweep).
    pub fn without_header(w: W, columns: usize) -> Self {
        Self {
            w: csv::WriterBuilder::new()
                .terminator(csv::Terminator::Any(b'\n'))
                .from_writer(w),
            field: String::new(),
            columns,
        }
    }

    /// One row; each field as `Display` writes it (an empty field is nothing between commas).
    pub fn row<I>(&mut self, fields: I) -> std::io::Result<()>
    where
        I: IntoIterator,
        I::Item: Display,
    {
        let mut n = 0;
        for f in fields {
            self.field.clear();
            let _ = write!(self.field, "{f}");
            self.w.write_field(&self.field).map_err(io)?;
            n += 1;
        }
        debug_assert_eq!(
            n, self.columns,
            "a row of {n} fields in a table of {}",
            self.columns
        );
        self.w.write_record(None::<&[u8]>).map_err(io)
    }

    /// Hands what is buffered to the writer (a sweep's row is on disk before the next point).
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }

    /// The writer, everything flushed.
    pub fn into_inner(self) -> std::io::Result<W> {
        self.w.into_inner().map_err(|e| e.into_error())
    }
}

/// The columns of a trajectory table (`simulate --csv`, `replay export` of a plant record).
pub const SAMPLE_COLUMNS: [&str; 9] = [
    "t_s",
    "z_m",
    "zdot_m_s",
    "w_m",
    "wdot_m_s",
    "current_a",
    "voltage_v",
    "gap_m",
    "force_n",
];

/// A trajectory sample's row: t, z, ż, w, ẇ, i, u, gap, force.
pub fn sample_row(s: &crate::sim::Sample) -> [f64; 9] {
    [
        s.t_s,
        s.z_m,
        s.zdot_m_s,
        s.w_m,
        s.wdot_m_s,
        s.current_a,
        s.voltage_v,
        s.gap_m,
        s.force_n,
    ]
}

/// Writes samples as a trajectory table; returns the writer, flushed.
pub fn write_samples<W: Write>(w: W, samples: &[crate::sim::Sample]) -> std::io::Result<W> {
    let mut t = Table::new(w, &SAMPLE_COLUMNS)?;
    for s in samples {
        t.row(sample_row(s))?;
    }
    t.into_inner()
}

/// A field that is empty when there is no value.
pub struct Opt<T>(pub Option<T>);

impl<T: Display> Display for Opt<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Some(v) => v.fmt(f),
            None => Ok(()),
        }
    }
}

/// A CSV text read back: its header, its complete rows, and the bytes of a last row cut
/// short (no line end: a crash mid-write), which are left out.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Rows {
    /// The first record.
    pub header: Vec<String>,
    /// The complete records after it.
    pub rows: Vec<Vec<String>>,
    /// Bytes of a last row cut short (0: none).
    pub cut: usize,
}

/// Reads a CSV text back (every row as wide as the header, or an error naming the line).
pub fn read_rows(text: &str) -> Result<Rows, String> {
    let cut = if text.is_empty() || text.ends_with('\n') {
        0
    } else {
        text.len() - text.rfind('\n').map_or(0, |i| i + 1)
    };
    let whole = &text[..text.len() - cut];
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(false)
        .from_reader(whole.as_bytes());
    let mut records = r.records();
    let header: Vec<String> = match records.next() {
        None => Vec::new(),
        Some(h) => h
            .map_err(|e| e.to_string())?
            .iter()
            .map(String::from)
            .collect(),
    };
    let mut rows = Vec::new();
    for rec in records {
        rows.push(
            rec.map_err(|e| e.to_string())?
                .iter()
                .map(String::from)
                .collect(),
        );
    }
    Ok(Rows { header, rows, cut })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_as_display_writes_them_and_fields_quoted_when_they_must_be() {
        let mut t = Table::new(Vec::new(), &["a", "b", "c"]).unwrap();
        t.row([1.5e-5f64, 0.1 + 0.2, f64::NAN]).unwrap();
        t.row(["x,y".to_string(), "say \"hi\"".into(), String::new()])
            .unwrap();
        t.row([Opt(Some(3u8)), Opt(None), Opt(Some(0))]).unwrap();
        let text = String::from_utf8(t.into_inner().unwrap()).unwrap();
        assert_eq!(
            text,
            "a,b,c\n0.000015,0.30000000000000004,NaN\n\"x,y\",\"say \"\"hi\"\"\",\n3,,0\n"
        );
        // Read back: the quoted fields whole.
        let r = read_rows(&text).unwrap();
        assert_eq!(r.header, ["a", "b", "c"]);
        assert_eq!(r.rows[1], ["x,y", "say \"hi\"", ""]);
        assert_eq!(r.cut, 0);
        // Every f64 written reads back to the same bits.
        for x in [1e-300, -2.5e17, std::f64::consts::PI, 7.0] {
            assert_eq!(rows_of(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
        }
    }

    fn rows_of(x: f64) -> String {
        let mut t = Table::new(Vec::new(), &["v"]).unwrap();
        t.row([x]).unwrap();
        let text = String::from_utf8(t.into_inner().unwrap()).unwrap();
        read_rows(&text).unwrap().rows[0][0].clone()
    }

    #[test]
    fn a_last_row_cut_short_is_left_out_and_measured() {
        let r = read_rows("i,v\n0,1\n1,2\n2,3.").unwrap();
        assert_eq!(r.header, ["i", "v"]);
        assert_eq!(r.rows.len(), 2);
        assert_eq!(r.cut, 4);
        assert_eq!(read_rows("").unwrap(), Rows::default());
        // A row of another width is an error, not a silent column shift.
        assert!(read_rows("i,v\n0,1,2\n").is_err());
    }
}
