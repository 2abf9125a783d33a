//! `inclino query`: aggregates of result columns by channel and interval, computed from
//! the results archive (docs/results-archive.md, "Query"). Only the day folders the range
//! needs are listed and opened; every file read is checked (schema, row group CRC-32s).

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};

use inclino::results_archive::RESULT_F64;
use inclino::results_archive::aggregate::{AggregateSpec, aggregate};

pub use inclino::results_archive::aggregate::{Stat, parse_every, utc};

#[derive(Debug, Clone)]
pub struct QueryOptions {
    pub archive: PathBuf,
    pub channels: Option<String>,
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
    pub every: String,
    pub stats: String,
    pub columns: String,
    pub output: PathBuf,
}

/// `1,5-9`: the channel ids.
pub fn parse_channels(text: &str) -> Result<Vec<u32>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim) {
        let bad = || format!("--channels `{part}`: give ids and ranges, `1,5-9`");
        match part.split_once('-') {
            Some((a, b)) => {
                let a: u32 = a.trim().parse().map_err(|_| bad())?;
                let b: u32 = b.trim().parse().map_err(|_| bad())?;
                if a > b {
                    return Err(bad());
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

pub fn parse_stats(text: &str) -> Result<Vec<Stat>, String> {
    text.split(',')
        .map(str::trim)
        .map(|s| match s {
            "mean" => Ok(Stat::Mean),
            "min" => Ok(Stat::Min),
            "max" => Ok(Stat::Max),
            p if p.starts_with('p') => p[1..]
                .parse::<f64>()
                .ok()
                .filter(|p| (0.0..=100.0).contains(p))
                .map(Stat::P)
                .ok_or_else(|| format!("--stat `{s}`: a percentile is p0 to p100 (`p95`)")),
            _ => Err(format!("--stat `{s}`: give mean, min, max or pNN")),
        })
        .collect()
}

/// Why a query gave no answer.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    /// An option that does not say a query (`--every`, `--stat`, `--channels`, ...).
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Archive(#[from] inclino::results_archive::ReadError),
    #[error("{path}: cannot write: {reason}")]
    Write { path: PathBuf, reason: String },
}

pub fn query(o: &QueryOptions) -> Result<String, QueryError> {
    let usage = QueryError::Usage;
    let every = parse_every(&o.every).map_err(usage)?;
    let stats = parse_stats(&o.stats).map_err(usage)?;
    let channels = o
        .channels
        .as_deref()
        .map(parse_channels)
        .transpose()
        .map_err(usage)?;
    let columns = parse_columns(&o.columns).map_err(usage)?;
    if let (Some(a), Some(b)) = (o.from_s, o.to_s)
        && a >= b
    {
        return Err(usage(format!("--from {a} is not before --to {b}")));
    }
    let parquet = match o.output.extension().and_then(|e| e.to_str()) {
        Some("csv") => false,
        Some("parquet") => true,
        _ => {
            return Err(usage(format!(
                "--output {}: name a .csv or a .parquet file",
                o.output.display()
            )));
        }
    };
    let started = std::time::Instant::now();
    let keep_values = stats.iter().any(|s| matches!(s, Stat::P(_)));
    let agg = aggregate(
        &o.archive,
        &AggregateSpec {
            from_s: o.from_s,
            to_s: o.to_s,
            every_s: every,
            channels,
            columns: columns.iter().map(|(i, _)| *i).collect(),
            keep_values,
            flag_mask: u32::MAX,
        },
    )?;
    let table = LongTable::of(&agg, every, &columns, &stats);
    let out_error = |e: &dyn std::fmt::Display| QueryError::Write {
        path: o.output.clone(),
        reason: e.to_string(),
    };
    if parquet {
        table.write_parquet(&o.output).map_err(|e| out_error(&e))?;
    } else {
        let text = table.csv();
        inclino::atomic::write_atomic(&o.output, text.as_bytes()).map_err(|e| out_error(&e))?;
    }
    Ok(format!(
        "{} rows into {} from {} results read in {} file(s) of {} day folder(s) in {:.3} s\n",
        table.channel.len(),
        o.output.display(),
        agg.rows_read,
        agg.files.len(),
        agg.days,
        started.elapsed().as_secs_f64()
    ))
}

/// `--columns`: each a results column, with its index in `RESULT_F64`.
fn parse_columns(text: &str) -> Result<Vec<(usize, &'static str)>, String> {
    text.split(',')
        .map(str::trim)
        .map(|c| {
            RESULT_F64
                .iter()
                .position(|n| *n == c)
                .map(|i| (i, RESULT_F64[i]))
                .ok_or_else(|| {
                    format!(
                        "--columns `{c}`: not a results column; one of {}",
                        RESULT_F64.join(", ")
                    )
                })
        })
        .collect()
}

/// The answer in long format: one row a (channel, interval, column) with values.
struct LongTable {
    channel: Vec<u32>,
    start_s: Vec<f64>,
    start: Vec<String>,
    column: Vec<String>,
    count: Vec<u64>,
    /// The names of the statistics, and a column of values each.
    stat_names: Vec<String>,
    stats: Vec<Vec<f64>>,
}

impl LongTable {
    fn of(
        agg: &inclino::results_archive::aggregate::Aggregates,
        every: f64,
        columns: &[(usize, &str)],
        stats: &[Stat],
    ) -> Self {
        let mut t = LongTable {
            channel: Vec::new(),
            start_s: Vec::new(),
            start: Vec::new(),
            column: Vec::new(),
            count: Vec::new(),
            stat_names: stats.iter().map(Stat::name).collect(),
            stats: vec![Vec::new(); stats.len()],
        };
        for ((channel, k), b) in &agg.buckets {
            for (ci, c) in b.cells.iter().enumerate() {
                if c.n == 0 {
                    continue;
                }
                let start = *k as f64 * every;
                t.channel.push(*channel);
                t.start_s.push(start);
                t.start.push(utc(start));
                t.column.push(columns[ci].1.to_string());
                t.count.push(c.n);
                for (s, col) in stats.iter().zip(t.stats.iter_mut()) {
                    col.push(c.stat(*s));
                }
            }
        }
        t
    }

    fn csv(&self) -> String {
        let mut text = format!(
            "channel,start_s,start,column,count,{}\n",
            self.stat_names.join(",")
        );
        for i in 0..self.channel.len() {
            text.push_str(&format!(
                "{},{},{},{},{}",
                self.channel[i], self.start_s[i], self.start[i], self.column[i], self.count[i]
            ));
            for col in &self.stats {
                text.push(',');
                text.push_str(&format!("{}", col[i]));
            }
            text.push('\n');
        }
        text
    }

    /// One Parquet file, written whole or not at all.
    fn write_parquet(&self, path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
        let mut fields = vec![
            Field::new("channel", DataType::UInt32, false),
            Field::new("start_s", DataType::Float64, false),
            Field::new("start", DataType::Utf8, false),
            Field::new("column", DataType::Utf8, false),
            Field::new("count", DataType::UInt64, false),
        ];
        for n in &self.stat_names {
            fields.push(Field::new(n, DataType::Float64, false));
        }
        let schema = Arc::new(Schema::new(fields));
        let mut arrays: Vec<ArrayRef> = vec![
            Arc::new(UInt32Array::from(self.channel.clone())),
            Arc::new(Float64Array::from(self.start_s.clone())),
            Arc::new(StringArray::from(self.start.clone())),
            Arc::new(StringArray::from(self.column.clone())),
            Arc::new(UInt64Array::from(self.count.clone())),
        ];
        for col in &self.stats {
            arrays.push(Arc::new(Float64Array::from(col.clone())));
        }
        let batch = RecordBatch::try_new(schema.clone(), arrays)?;
        let mut file = inclino::atomic::AtomicFile::create(path)?;
        let mut bytes = Vec::new();
        {
            let mut w = parquet::arrow::ArrowWriter::try_new(&mut bytes, schema, None)?;
            w.write(&batch)?;
            w.close()?;
        }
        file.write_all(&bytes)?;
        file.flush()?;
        file.commit()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_parse() {
        assert_eq!(parse_every("1h").unwrap(), 3600.0);
        assert_eq!(parse_every("1d").unwrap(), 86_400.0);
        assert_eq!(parse_every("90").unwrap(), 90.0);
        assert!(parse_every("0h").is_err() && parse_every("1w").is_err());
        assert_eq!(parse_channels("1,5-7,3").unwrap(), vec![1, 3, 5, 6, 7]);
        assert!(parse_channels("7-5").is_err());
        assert_eq!(
            parse_stats("mean,p95").unwrap(),
            vec![Stat::Mean, Stat::P(95.0)]
        );
        assert!(parse_stats("median").is_err());
        assert_eq!(utc(1_797_379_200.0 + 3723.5), "2026-12-16T01:02:03Z");
    }
}
