//! TensorBoard event files of a run's scalars, beside its CSV logs (`tensorboard/<log>/`, one
//! folder per writing process, so TensorBoard shows them as runs `learner`, `eval`,
//! `connectivity` and never sees two writers in one folder).
//!
//! Written by hand: the format is a few dozen lines (TFRecord framing with masked CRC-32C
//! around an `Event` protobuf holding `Summary.Value.simple_value`), while the crates that
//! write it pull in a protobuf code generator and are unmaintained.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file name TensorBoard looks for (`events.out.tfevents.*`).
pub const EVENT_FILE: &str = "events.out.tfevents.anf";

/// One event file being written.
pub struct EventFile {
    path: PathBuf,
    file: File,
}

impl EventFile {
    /// Creates (or empties) `dir/events.out.tfevents.anf` and writes the version event
    /// TensorBoard expects first.
    pub fn create(dir: &Path) -> std::io::Result<EventFile> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(EVENT_FILE);
        let mut file = File::create(&path)?;
        let mut version = Vec::new();
        field_bytes(&mut version, 3, b"brain.Event:2");
        file.write_all(&record(&event(now(), 0, &version)))?;
        file.flush()?;
        Ok(EventFile { path, file })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one event with the `(tag, value)` scalars at `step`, flushed. Each record is
    /// one `write` of the whole record, so a kill leaves at most one torn record at the end
    /// (which TensorBoard skips) and a rebuild replaces it.
    pub fn scalars(&mut self, step: u64, values: &[(String, f64)]) -> std::io::Result<()> {
        if values.is_empty() {
            return Ok(());
        }
        let mut summary = Vec::new();
        for (tag, value) in values {
            let mut entry = Vec::new();
            field_bytes(&mut entry, 1, tag.as_bytes());
            // simple_value: field 2, wire type 5 (32-bit float).
            entry.push((2 << 3) | 5);
            entry.extend_from_slice(&(*value as f32).to_le_bytes());
            field_bytes(&mut summary, 1, &entry);
        }
        let mut body = Vec::new();
        field_bytes(&mut body, 5, &summary);
        let step = i64::try_from(step).unwrap_or(i64::MAX);
        self.file.write_all(&record(&event(now(), step, &body)))?;
        self.file.flush()
    }
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// An `Event` message: wall_time (field 1, double), step (field 2, varint), then `body`
/// (the already-encoded file_version or summary field).
fn event(wall_time: f64, step: i64, body: &[u8]) -> Vec<u8> {
    let mut out = vec![(1 << 3) | 1];
    out.extend_from_slice(&wall_time.to_le_bytes());
    out.push(2 << 3);
    varint(&mut out, step as u64);
    out.extend_from_slice(body);
    out
}

/// A length-delimited field (wire type 2).
fn field_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    varint(out, u64::from(field << 3 | 2));
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8 & 0x7f) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

/// TFRecord framing: length (u64 LE), masked CRC of the length, data, masked CRC of the data.
fn record(data: &[u8]) -> Vec<u8> {
    let length = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&length);
    out.extend_from_slice(&masked_crc(&length).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Scalars of a CSV data row: the columns `pick` accepts that parse as finite numbers,
/// tagged `prefix/column`.
pub(crate) fn csv_scalars(
    prefix: &str,
    header: &[&str],
    fields: &[&str],
    pick: impl Fn(&str) -> bool,
) -> Vec<(String, f64)> {
    header
        .iter()
        .zip(fields)
        .filter(|(name, _)| pick(name))
        .filter_map(|(name, text)| {
            text.parse::<f64>().ok().filter(|v| v.is_finite()).map(|v| (format!("{prefix}/{name}"), v))
        })
        .collect()
}
