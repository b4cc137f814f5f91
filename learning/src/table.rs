//! The CSV files of runs and experiments, written and read with `csv` and serde: a file's
//! columns are the fields of a `#[derive(Serialize)]` (or `Deserialize`) row type, in
//! order, named as the fields are (or by `#[serde(rename)]`).
//!
//! Numbers print as they always have: integers as `csv` prints them (as `{}` does);
//! floats that the files print with Rust's `{}` ([`Shortest`]) or with a fixed number of
//! decimals ([`Fixed`]) are fields of those types, not bare `f64`s (`csv` would print an
//! `f64` with `ryu`: `1.0` where `{}` gives `1`, `1e-7` for `0.0000001`).

use serde::de::DeserializeOwned;
use serde::{Serialize, Serializer};
use std::fmt;

/// A float printed as `{}` prints it (the shortest text that reads back the same, never
/// in exponent form).
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd)]
pub struct Shortest(pub f64);

impl Serialize for Shortest {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&self.0)
    }
}

/// A float printed with `D` decimals (`{:.D}`).
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd)]
pub struct Fixed<const D: usize>(pub f64);

impl<const D: usize> fmt::Display for Fixed<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.*}", D, self.0)
    }
}

impl<const D: usize> Serialize for Fixed<D> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// `#[serde(serialize_with = "table::shortest")]`: an `f64` field printed as [`Shortest`].
pub fn shortest<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    Shortest(*v).serialize(s)
}

/// `#[serde(serialize_with = "table::digit")]`: a `bool` field printed `1` or `0`.
pub fn digit<S: Serializer>(v: &bool, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u8(u8::from(*v))
}

/// A float in exponent form with `D` decimals (`{:.De}`).
#[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd)]
pub struct Exp<const D: usize>(pub f64);

impl<const D: usize> Serialize for Exp<D> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&format_args!("{:.*e}", D, self.0))
    }
}

/// The header of row type `R`: its fields' names, as the writer puts them on the first
/// line (taken from the serialization of a default row, so that a file of no rows has
/// its header too).
pub fn header<R: Serialize + Default>() -> Result<csv::StringRecord, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(R::default())?;
    let bytes = finish(w)?;
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(&bytes[..]);
    match r.records().next() {
        Some(h) => h,
        None => Ok(csv::StringRecord::new()),
    }
}

/// A CSV writer into memory whose header (`R`'s) is written.
pub fn writer<R: Serialize + Default>() -> Result<csv::Writer<Vec<u8>>, csv::Error> {
    let mut w = headless();
    w.write_record(&header::<R>()?)?;
    Ok(w)
}

/// A CSV writer into memory that writes no header (rows appended to a file that has one).
pub fn headless() -> csv::Writer<Vec<u8>> {
    csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new())
}

/// The bytes a writer of [`writer`] or [`headless`] holds.
pub fn finish(w: csv::Writer<Vec<u8>>) -> Result<Vec<u8>, csv::Error> {
    w.into_inner().map_err(|e| e.into_error().into())
}

/// The text of a CSV file of `rows`, with `R`'s header.
pub fn to_bytes<R: Serialize + Default>(
    rows: impl IntoIterator<Item = R>,
) -> Result<Vec<u8>, csv::Error> {
    let mut w = writer::<R>()?;
    for r in rows {
        w.serialize(r)?;
    }
    finish(w)
}

/// The text of a CSV file of `rows`, with `R`'s header, as a `String`.
pub fn to_string<R: Serialize + Default>(
    rows: impl IntoIterator<Item = R>,
) -> Result<String, csv::Error> {
    // csv writes the UTF-8 of the strings it is given, and separators.
    Ok(String::from_utf8(to_bytes(rows)?).unwrap_or_default())
}

/// The rows of the CSV text `bytes` (its first line a header naming `R`'s fields; rows
/// may lack trailing columns that `R` defaults). `name` names the file in errors, which
/// give the line and field too.
pub fn from_bytes<R: DeserializeOwned>(bytes: &[u8], name: &str) -> Result<Vec<R>, TableError> {
    let mut rdr = csv::ReaderBuilder::new().flexible(true).from_reader(bytes);
    rdr.deserialize()
        .collect::<Result<Vec<R>, csv::Error>>()
        .map_err(|source| TableError {
            name: name.to_string(),
            source,
        })
}

/// A CSV file that does not read.
#[derive(Debug, thiserror::Error)]
#[error("{name}: {}", describe(source))]
pub struct TableError {
    pub name: String,
    pub source: csv::Error,
}

/// The csv error in words, with the line (csv counts from 1, the header included).
fn describe(e: &csv::Error) -> String {
    let line = e.position().map(|p| p.line());
    match (e.kind(), line) {
        (csv::ErrorKind::Deserialize { err, .. }, Some(l)) => match err.field() {
            Some(f) => format!("line {l}: column {}: {}", f + 1, err.kind()),
            None => format!("line {l}: {}", err.kind()),
        },
        (_, Some(l)) => format!("line {l}: {e}"),
        (_, None) => e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Default, Serialize)]
    struct Row {
        a: u32,
        b: Shortest,
        c: Fixed<3>,
        #[serde(rename = "d_e")]
        d: Exp<2>,
        e: Option<Fixed<1>>,
        f: bool,
    }

    #[test]
    fn floats_print_as_the_format_macros_print_them() {
        let rows = [Row {
            a: 7,
            b: Shortest(1.0),
            c: Fixed(0.12345),
            d: Exp(0.000123),
            e: None,
            f: true,
        }];
        assert_eq!(
            to_string(rows).expect("csv"),
            "a,b,c,d_e,e,f\n7,1,0.123,1.23e-4,,true\n"
        );
        assert_eq!(
            to_string(Vec::<Row>::new()).expect("csv"),
            "a,b,c,d_e,e,f\n"
        );
        assert_eq!(
            to_string([Row {
                b: Shortest(1e-7),
                e: Some(Fixed(2.5)),
                ..Row::default()
            }])
            .expect("csv"),
            "a,b,c,d_e,e,f\n0,0.0000001,0.000,0.00e0,2.5,false\n"
        );
    }

    #[derive(Debug, Deserialize, PartialEq)]
    struct In {
        x: u32,
        y: f64,
    }

    #[test]
    fn a_bad_field_is_named_with_its_file_and_line() {
        let rows: Vec<In> = from_bytes(b"x,y\n1,2.5\n", "t.csv").expect("reads");
        assert_eq!(rows, [In { x: 1, y: 2.5 }]);
        let e = from_bytes::<In>(b"x,y\n1,2.5\n2,oops\n", "t.csv").expect_err("bad");
        let msg = e.to_string();
        assert!(msg.starts_with("t.csv: line 3: column 2: "), "{msg}");
    }
}
