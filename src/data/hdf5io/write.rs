//! Writing D4RL's HDF5 layout as its collection scripts do (float32, h5py's bool enum,
//! chunked + gzip), through a temporary file renamed when complete.

use super::{h5_err, io_err};
use crate::data::target_lock::TargetLock;
use crate::data::{DataError, Dataset};
use hdf5::types::VarLenUnicode;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A metadata value to write.
#[derive(Debug, Clone, PartialEq)]
pub enum MetaValue {
    /// A UTF-8 string (h5py reads it as `str`/`bytes`).
    Str(String),
    /// An integer scalar.
    Int(i64),
    /// A float scalar.
    Float(f64),
}

enum ColumnKind {
    F32,
    Bool,
}

struct Column {
    kind: ColumnKind,
    width: usize,
    one_d: bool,
    ds: hdf5::Dataset,
    rows: usize,
}

/// Writes a D4RL-layout file block by block, so collection of millions of steps needs no
/// more memory than one block. The file is written under a temporary name next to the target
/// and renamed by [`DatasetWriter::finish`]; dropped unfinished, the temporary file is removed.
/// Two writers of one target are refused rather than sharing the temporary file.
pub struct DatasetWriter {
    file: Option<hdf5::File>,
    tmp: PathBuf,
    target: PathBuf,
    columns: BTreeMap<String, Column>,
    finished: bool,
    // Last: released after the drop has removed an unfinished temporary file.
    _lock: TargetLock,
}

impl DatasetWriter {
    /// Starts writing `target` (through `target.partial`), or fails if another writer holds
    /// it.
    pub fn create(target: &Path) -> Result<DatasetWriter, DataError> {
        let mut name = target
            .file_name()
            .ok_or_else(|| DataError::Invalid(format!("{}: not a file name", target.display())))?
            .to_os_string();
        name.push(".partial");
        let tmp = target.with_file_name(name);
        let lock = TargetLock::take(target, &tmp)?;
        let file = hdf5::File::create(&tmp).map_err(|cause| DataError::Hdf5 {
            file: tmp.clone(),
            key: None,
            cause,
        })?;
        crate::data::hdf5_fd::close_on_exec(&file);
        Ok(DatasetWriter {
            file: Some(file),
            tmp,
            target: target.to_path_buf(),
            columns: BTreeMap::new(),
            finished: false,
            _lock: lock,
        })
    }

    fn err<'a>(&'a self, key: &'a str) -> impl FnOnce(hdf5::Error) -> DataError + 'a {
        h5_err(&self.tmp, key)
    }

    fn file(&self) -> Result<&hdf5::File, DataError> {
        self.file.as_ref().ok_or_else(|| {
            DataError::Invalid(format!("{}: writer already finished", self.tmp.display()))
        })
    }

    /// Declares a per-step column: `width` 0 means a `(N,)` vector, otherwise `(N, width)`.
    pub fn add_column(&mut self, key: &str, width: usize, boolean: bool) -> Result<(), DataError> {
        let f = self.file()?;
        let elems = width.max(1);
        // About 64 KiB per chunk: small enough for partial reads, big enough for gzip.
        let chunk_rows = (16384 / elems).clamp(64, 16384);
        let builder = if boolean {
            f.new_dataset::<bool>()
        } else {
            f.new_dataset::<f32>()
        };
        let ds = if width == 0 {
            builder
                .chunk((chunk_rows,))
                .deflate(4)
                .shape((0..,))
                .create(key)
        } else {
            builder
                .chunk((chunk_rows, width))
                .deflate(4)
                .shape((0.., width))
                .create(key)
        }
        .map_err(self.err(key))?;
        self.columns.insert(
            key.to_string(),
            Column {
                kind: if boolean {
                    ColumnKind::Bool
                } else {
                    ColumnKind::F32
                },
                width: elems,
                one_d: width == 0,
                ds,
                rows: 0,
            },
        );
        Ok(())
    }

    fn column(&mut self, key: &str, rows: usize, len: usize) -> Result<&mut Column, DataError> {
        let tmp = self.tmp.clone();
        let col = self.columns.get_mut(key).ok_or_else(|| {
            DataError::Invalid(format!(
                "{}: column {key:?} was never declared",
                tmp.display()
            ))
        })?;
        if len != rows * col.width {
            return Err(DataError::Invalid(format!(
                "{}: column {key:?}: {len} values are not {rows} rows of width {}",
                tmp.display(),
                col.width
            )));
        }
        Ok(col)
    }

    fn grow(
        col: &mut Column,
        rows: usize,
        tmp: &Path,
        key: &str,
    ) -> Result<(usize, usize), DataError> {
        let start = col.rows;
        let end = start + rows;
        let resized = if col.one_d {
            col.ds.resize((end,))
        } else {
            col.ds.resize((end, col.width))
        };
        resized.map_err(h5_err(tmp, key))?;
        col.rows = end;
        Ok((start, end))
    }

    /// Appends `values.len() / width` rows of floats to `key`.
    pub fn append_f32(&mut self, key: &str, values: &[f32]) -> Result<(), DataError> {
        let tmp = self.tmp.clone();
        let width = self.columns.get(key).map_or(1, |c| c.width);
        let rows = values.len() / width;
        let col = self.column(key, rows, values.len())?;
        if !matches!(col.kind, ColumnKind::F32) {
            return Err(DataError::Invalid(format!("column {key:?} holds bools")));
        }
        if rows == 0 {
            return Ok(());
        }
        let (start, end) = Self::grow(col, rows, &tmp, key)?;
        let res = if col.one_d {
            col.ds.write_slice(values, start..end)
        } else {
            let view = ndarray::ArrayView2::from_shape((rows, col.width), values)
                .map_err(|e| DataError::Invalid(format!("column {key:?}: {e}")))?;
            col.ds.write_slice(view, (start..end, ..))
        };
        res.map_err(h5_err(&tmp, key))
    }

    /// Appends rows of flags to the `(N,)` bool column `key`.
    pub fn append_bool(&mut self, key: &str, values: &[bool]) -> Result<(), DataError> {
        let tmp = self.tmp.clone();
        let col = self.column(key, values.len(), values.len())?;
        if !matches!(col.kind, ColumnKind::Bool) {
            return Err(DataError::Invalid(format!("column {key:?} holds floats")));
        }
        if values.is_empty() {
            return Ok(());
        }
        let (start, end) = Self::grow(col, values.len(), &tmp, key)?;
        col.ds
            .write_slice(values, start..end)
            .map_err(h5_err(&tmp, key))
    }

    /// Writes a scalar under `key` (e.g. `metadata/seed`), creating groups as needed.
    pub fn set_meta(&mut self, key: &str, value: &MetaValue) -> Result<(), DataError> {
        let f = self.file()?;
        let err = || h5_err(&self.tmp, key);
        // Intermediate groups (`metadata/`) are created as h5py does.
        let g = f;
        let name = key;
        match value {
            MetaValue::Str(s) => {
                let v: VarLenUnicode = s
                    .parse()
                    .map_err(|e| DataError::Invalid(format!("metadata {key:?}: {e}")))?;
                g.new_dataset::<VarLenUnicode>()
                    .create(name)
                    .and_then(|d| d.write_scalar(&v))
            }
            MetaValue::Int(i) => g
                .new_dataset::<i64>()
                .create(name)
                .and_then(|d| d.write_scalar(i)),
            MetaValue::Float(x) => g
                .new_dataset::<f64>()
                .create(name)
                .and_then(|d| d.write_scalar(x)),
        }
        .map_err(err())
    }

    /// Checks every column has the same number of rows, closes the file and renames it to
    /// the target. Returns the row count.
    pub fn finish(mut self) -> Result<usize, DataError> {
        let rows: Vec<(String, usize)> = self
            .columns
            .iter()
            .map(|(k, c)| (k.clone(), c.rows))
            .collect();
        let n = rows.first().map_or(0, |r| r.1);
        if let Some((key, got)) = rows.iter().find(|r| r.1 != n) {
            return Err(DataError::Invalid(format!(
                "{}: column {key:?} has {got} rows, {} has {n}",
                self.tmp.display(),
                rows[0].0
            )));
        }
        self.columns.clear();
        if let Some(f) = self.file.take() {
            f.close().map_err(|cause| DataError::Hdf5 {
                file: self.tmp.clone(),
                key: None,
                cause,
            })?;
        }
        std::fs::rename(&self.tmp, &self.target).map_err(io_err(&self.target))?;
        self.finished = true;
        Ok(n)
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        if !self.finished {
            self.columns.clear();
            self.file.take();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes a whole in-memory dataset (used by `reg dataset concat`): float32 arrays, bool
/// flags, its infos, and `metadata` as given.
pub fn write(
    target: &Path,
    d: &Dataset,
    metadata: &[(String, MetaValue)],
) -> Result<usize, DataError> {
    let mut w = DatasetWriter::create(target)?;
    w.add_column("observations", d.obs_dim, false)?;
    w.add_column("actions", d.act_dim, false)?;
    w.add_column("rewards", 0, false)?;
    w.add_column("terminals", 0, true)?;
    w.add_column("timeouts", 0, true)?;
    if d.next_observations.is_some() {
        w.add_column("next_observations", d.obs_dim, false)?;
    }
    for (name, t) in &d.infos {
        w.add_column(
            &format!("infos/{name}"),
            if t.one_d { 0 } else { t.width },
            false,
        )?;
    }
    w.append_f32("observations", &d.observations)?;
    w.append_f32("actions", &d.actions)?;
    w.append_f32("rewards", &d.rewards)?;
    w.append_bool("terminals", &d.terminals)?;
    let timeouts = d.timeouts.clone().unwrap_or_else(|| vec![false; d.len()]);
    w.append_bool("timeouts", &timeouts)?;
    if let Some(next) = &d.next_observations {
        w.append_f32("next_observations", next)?;
    }
    for (name, t) in &d.infos {
        w.append_f32(&format!("infos/{name}"), &t.data)?;
    }
    for (k, v) in metadata {
        w.set_meta(k, v)?;
    }
    w.finish()
}

/// Checks that a command may write the dataset `out`: not one of its own `inputs` (the same
/// file under any path), and not an existing file unless `force`; creates a missing parent
/// folder. Every command that writes a dataset file asks this first, so none overwrites
/// anything silently.
pub fn prepare_output(out: &Path, force: bool, inputs: &[&Path]) -> Result<(), DataError> {
    let invalid = |m: String| DataError::Invalid(format!("{}: {m}", out.display()));
    if out.is_dir() {
        return Err(invalid("is a folder; name the output file".into()));
    }
    if out.exists() {
        let same = |input: &Path| match (out.canonicalize(), input.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if inputs.iter().any(|i| same(i)) {
            return Err(invalid(
                "is also an input of this command; write the result to another file".into(),
            ));
        }
        if !force {
            return Err(invalid("exists; pass --force to replace it".into()));
        }
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|cause| DataError::Io {
            file: dir.to_path_buf(),
            cause,
        })?;
    }
    Ok(())
}
