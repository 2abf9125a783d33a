//! The integrity check of both archives: one CRC-32 over a record batch's columns
//! (docs/record-replay-resume.md and docs/results-archive.md, "Integrity").

use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;

/// One CRC-32 per column, combined in column order: the CRC of each column's values
/// (little-endian), column after column, over any split of the rows into batches.
pub(crate) struct ColumnHashers(Vec<crc32fast::Hasher>);

impl ColumnHashers {
    pub(crate) fn new(columns: usize) -> Self {
        Self((0..columns).map(|_| crc32fast::Hasher::new()).collect())
    }

    pub(crate) fn update(&mut self, batch: &RecordBatch) {
        for (h, c) in self.0.iter_mut().zip(batch.columns()) {
            let data = c.to_data();
            let width = match c.data_type() {
                DataType::UInt32 => 4,
                _ => 8,
            };
            let bytes = data.buffers()[0].as_slice();
            let start = data.offset() * width;
            h.update(&bytes[start..start + data.len() * width]);
        }
    }

    /// The CRC-32 of one batch's columns.
    pub(crate) fn of(batch: &RecordBatch) -> u32 {
        let mut h = Self::new(batch.num_columns());
        h.update(batch);
        h.finish()
    }

    pub(crate) fn finish(self) -> u32 {
        let mut it = self.0.into_iter();
        let Some(mut first) = it.next() else {
            return 0;
        };
        for h in it {
            first.combine(&h);
        }
        first.finalize()
    }
}
