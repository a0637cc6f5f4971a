//! CSV files, read and written through the `csv` crate (RFC 4180: a field holding a comma, a
//! quote or a line break is quoted, a quote doubled), so every CSV file of triboflow is read and
//! written by one piece of code. Reading trims the fields, skips blank lines and keeps each row's
//! line, so that errors name the file, the line and the column.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// A CSV file read whole: its header and its data rows, each with its 1-based line.
pub struct Table {
    pub path: PathBuf,
    pub header: Vec<String>,
    pub rows: Vec<(usize, csv::StringRecord)>,
}

impl Table {
    /// Parses `text`, the contents of `path` (named in errors). Rows may have any number of
    /// fields: the readers check what they need.
    pub fn parse(path: &Path, text: &str) -> Result<Table> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records();
        let header = match records.next() {
            Some(r) => r
                .with_context(|| format!("{}: bad header", path.display()))?
                .iter()
                .map(str::to_string)
                .collect(),
            None => Vec::new(),
        };
        // The line of a record from its byte offset, which is where the previous record ended:
        // the blank lines the reader skips come first (its own line count leaves them out).
        let bytes = text.as_bytes();
        let (mut line, mut counted) = (1, 0);
        let mut line_at = |mut byte: usize| {
            while byte < bytes.len() && (bytes[byte] == b'\n' || bytes[byte] == b'\r') {
                byte += 1;
            }
            line += bytes[counted..byte].iter().filter(|&&b| b == b'\n').count();
            counted = byte;
            line
        };
        let rows = records
            .map(|r| {
                let r = r.map_err(|e| {
                    let at = e.position().map_or(0, |p| p.byte() as usize);
                    anyhow::anyhow!("{}:{}: {e}", path.display(), line_at(at))
                })?;
                let at = r.position().map_or(0, |p| p.byte() as usize);
                Ok((line_at(at), r))
            })
            .collect::<Result<_>>()?;
        Ok(Table {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    /// Reads `path`; `Ok(None)` if the file does not exist.
    pub fn read(path: &Path) -> Result<Option<Table>> {
        match std::fs::read_to_string(path) {
            Ok(text) => Table::parse(path, &text).map(Some),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }

    /// The index of column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// An error unless every row has as many fields as the header.
    pub fn require_rectangular(&self) -> Result<()> {
        for (line, r) in &self.rows {
            if r.len() != self.header.len() {
                bail!(
                    "{}:{line}: expected {} fields, found {}",
                    self.path.display(),
                    self.header.len(),
                    r.len()
                );
            }
        }
        Ok(())
    }

    /// The column `name` parsed as numbers; `Ok(None)` if there is no such column.
    pub fn numeric(&self, name: &str) -> Result<Option<Vec<f64>>> {
        let Some(col) = self.column(name) else {
            return Ok(None);
        };
        self.rows
            .iter()
            .map(|(line, r)| {
                let cell = r.get(col).unwrap_or("");
                cell.parse::<f64>().map_err(|_| {
                    anyhow::anyhow!(
                        "{}:{line}: column `{name}`: `{cell}` is not a number",
                        self.path.display()
                    )
                })
            })
            .collect::<Result<Vec<f64>>>()
            .map(Some)
    }

    /// Like [`Table::numeric`], but a missing column is an error.
    pub fn required(&self, name: &str) -> Result<Vec<f64>> {
        self.numeric(name)?
            .with_context(|| format!("{}: missing column `{name}`", self.path.display()))
    }
}

/// How [`csv_text`] quotes the fields of its rows (the header's only where needed).
#[derive(Clone, Copy)]
pub enum Quote {
    /// Only fields that need it (a comma, a quote, a line break).
    Needed,
    /// Also every field that is not a number (the reason column of `run_log.csv`).
    Text,
}

/// CSV text: `header`, then one line per row of already formatted cells.
pub fn csv_text<H, R, C>(header: &[H], rows: R, quote: Quote) -> String
where
    H: AsRef<[u8]>,
    R: IntoIterator,
    R::Item: IntoIterator<Item = C>,
    C: AsRef<[u8]>,
{
    const IN_MEMORY: &str = "writing CSV into memory cannot fail";
    let writer = |style| {
        csv::WriterBuilder::new()
            .quote_style(style)
            .flexible(true)
            .from_writer(Vec::new())
    };
    let mut w = writer(csv::QuoteStyle::Necessary);
    w.write_record(header).expect(IN_MEMORY);
    let mut text = w.into_inner().expect(IN_MEMORY);
    let mut w = writer(match quote {
        Quote::Needed => csv::QuoteStyle::Necessary,
        Quote::Text => csv::QuoteStyle::NonNumeric,
    });
    for row in rows {
        w.write_record(row).expect(IN_MEMORY);
    }
    text.extend(w.into_inner().expect(IN_MEMORY));
    String::from_utf8(text).expect("cells are UTF-8")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_round_trip_and_rows_keep_their_lines() {
        let text = csv_text(
            &["name", "value"],
            [["a, \"b\"", "1e0"], ["plain", "2e0"]],
            Quote::Needed,
        );
        assert_eq!(text, "name,value\n\"a, \"\"b\"\"\",1e0\nplain,2e0\n");
        let t = Table::parse(Path::new("t.csv"), &format!("{text}\n\n3,x\n")).unwrap();
        assert_eq!(&t.rows[0].1[0], "a, \"b\"");
        assert_eq!(t.rows[2].0, 6);
        let e = t.required("value").unwrap_err().to_string();
        assert_eq!(e, "t.csv:6: column `value`: `x` is not a number");
    }

    #[test]
    fn the_reason_of_a_run_log_row_is_quoted_and_its_numbers_are_not() {
        let text = csv_text(
            &["from_time", "reason"],
            [["1.5e-3", "reached the end time"]],
            Quote::Text,
        );
        assert_eq!(text, "from_time,reason\n1.5e-3,\"reached the end time\"\n");
    }
}
