//! Checkpoints: one safetensors file with every network (targets included), the Adam
//! moments, and in its metadata header the step, Adam step counts, RNG state, env, dims,
//! algorithm, hyperparameters, dataset name and hash, and the reg version.
//!
//! Tensor names are plain (`actor.l0.weight`, `q1_target.l1.bias`,
//! `adam.actor.m.actor.l0.weight`), f32, so any safetensors reader opens the file.

use super::adam::Adam;
use super::policy::{GaussianPolicy, TanhGaussianPolicy};
use super::sac::SacConfig;
use super::{AlgoError, Learner, StatsAccumulator, TrainConfig};
use crate::policy::Policy;
use crate::run::write_atomic;
use candle_core::{Device, Tensor, Var};
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Value of the `format` metadata key.
pub const FORMAT: &str = "reg-checkpoint-v1";

/// What a checkpoint's metadata says.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointInfo {
    /// Canonical env name.
    pub env: String,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Hyperparameters (algorithm included).
    pub config: TrainConfig,
    /// Dataset name.
    pub dataset: String,
    /// SHA-256 (hex) of the training transitions.
    pub dataset_sha256: String,
    /// Updates done when it was written.
    pub step: usize,
    /// `reg` version that wrote it.
    pub reg_version: String,
}

/// A checkpoint restored into a runnable learner.
#[derive(Debug)]
pub struct Checkpoint {
    /// The metadata.
    pub info: CheckpointInfo,
    /// Networks, optimizers, step and RNG exactly as saved.
    pub learner: Learner,
    /// The partial log-interval sums at save time.
    pub log_acc: StatsAccumulator,
}

fn ckpt_err(path: &Path, message: impl Into<String>) -> AlgoError {
    AlgoError::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Writes `learner` to `path` atomically (a temporary file in the same directory, then a
/// rename), so a crash never leaves a truncated checkpoint under the final name.
pub fn save(
    learner: &Learner,
    dataset_sha256: &str,
    log_acc: &StatsAccumulator,
    path: &Path,
) -> Result<(), AlgoError> {
    let tensors = state_tensors(
        &learner.nets.named_vars(),
        &[
            ("actor", &learner.opt.actor),
            ("value", &learner.opt.value),
            ("critic", &learner.opt.critic),
        ],
    );
    let c = &learner.config;
    let mut meta = HashMap::new();
    meta.insert("reg_version".into(), env!("CARGO_PKG_VERSION").into());
    meta.insert("env".into(), c.env.clone());
    meta.insert("obs_dim".into(), learner.obs_dim.to_string());
    meta.insert("act_dim".into(), learner.act_dim.to_string());
    meta.insert("algo".into(), c.algo.name().into());
    meta.insert("hyperparameters".into(), json(c));
    meta.insert("dataset".into(), c.dataset.clone());
    meta.insert("dataset_sha256".into(), dataset_sha256.into());
    meta.insert("step".into(), learner.step.to_string());
    let adam_steps = [
        learner.opt.actor.step,
        learner.opt.value.step,
        learner.opt.critic.step,
    ];
    meta.insert("adam_steps".into(), json(&adam_steps));
    meta.insert("rng".into(), json(&learner.rng));
    meta.insert("log_acc".into(), json(log_acc));
    write_tensors(path, &tensors, meta)
}

/// The tensors a checkpoint stores: `vars` under their names, then the moments of each
/// named optimizer (`adam.<name>.m.<param>`, `adam.<name>.v.<param>`); the inverse of
/// [`CheckpointFile::restore`].
pub fn state_tensors(
    vars: &[(String, Var)],
    optimizers: &[(&str, &Adam)],
) -> Vec<(String, Tensor)> {
    let mut tensors: Vec<(String, Tensor)> = vars
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    for (name, opt) in optimizers {
        tensors.extend(opt.state_tensors(name));
    }
    tensors
}

/// Writes `tensors` (f32) with `meta` (the `format` key is added) to `path` atomically: the
/// writer behind [`save`] and the checkpoints of algorithms with their own layout (SAC,
/// `super::sac::learner`).
pub fn write_tensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    mut meta: HashMap<String, String>,
) -> Result<(), AlgoError> {
    let mut buffers = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let values = t.flatten_all()?.to_vec1::<f32>()?;
        let bad = values.iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            return Err(ckpt_err(
                path,
                format!(
                    "not written: tensor {name} has {bad} non-finite values (the run diverged)"
                ),
            ));
        }
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        buffers.push((name.clone(), t.dims().to_vec(), bytes));
    }
    let views = buffers
        .iter()
        .map(|(name, shape, bytes)| {
            TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(|e| ckpt_err(path, format!("tensor {name}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    meta.insert("format".to_string(), FORMAT.to_string());
    let bytes = safetensors::tensor::serialize(views, Some(meta))
        .map_err(|e| ckpt_err(path, e.to_string()))?;
    Ok(write_atomic(
        path,
        &sorted_header(&bytes).map_err(|m| ckpt_err(path, m))?,
    )?)
}

/// The safetensors file `bytes` with its JSON header rewritten with sorted keys (the
/// metadata map comes out of `serialize` in a random order), padded with spaces to the same
/// 8-byte alignment: identical runs give byte-identical files.
fn sorted_header(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("serialized file shorter than its header length")?;
    let n = u64::from_le_bytes(len_bytes) as usize;
    let header = bytes
        .get(8..8 + n)
        .ok_or("serialized header out of bounds")?;
    // serde_json's maps are ordered by key.
    let value: serde_json::Value =
        serde_json::from_slice(header).map_err(|e| format!("serialized header: {e}"))?;
    let mut text = serde_json::to_string(&value).map_err(|e| e.to_string())?;
    while text.len() % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(bytes.len() - n + text.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// The metadata every reg checkpoint carries, whatever wrote it (offline trainer or SAC).
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointHeader {
    /// Canonical env name.
    pub env: String,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// `reg`, `iql`, `bc` or `sac`.
    pub algo: String,
    /// Dataset name (`online` for SAC).
    pub dataset: String,
    /// Steps done when it was written (updates offline, env steps for SAC).
    pub step: usize,
    /// `reg` version that wrote it.
    pub reg_version: String,
    /// The run's `score_reference` (offline runs on a dataset that carries its own).
    pub score_reference: Option<[f64; 2]>,
}

/// Reads the common metadata of any reg checkpoint (offline or SAC).
pub fn read_header(path: &Path) -> Result<CheckpointHeader, AlgoError> {
    CheckpointFile::open(path)?.header()
}

/// `(shape, row-major values)` of an f32 tensor read from a checkpoint.
pub type F32Tensor = (Vec<usize>, Vec<f32>);

/// A reg checkpoint opened for reading: metadata and f32 tensors by name, for algorithms
/// with their own layout (SAC).
pub struct CheckpointFile {
    raw: Raw,
}

impl CheckpointFile {
    /// Reads `path` and checks it is a reg checkpoint.
    pub fn open(path: &Path) -> Result<CheckpointFile, AlgoError> {
        Ok(CheckpointFile {
            raw: Raw::read(path)?,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.raw.path
    }

    /// A metadata value (an error names the missing key).
    pub fn meta(&self, key: &str) -> Result<&str, AlgoError> {
        self.raw.get(key)
    }

    /// A metadata value parsed as JSON.
    pub fn parse<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, AlgoError> {
        self.raw.parse(key)
    }

    /// The common metadata.
    pub fn header(&self) -> Result<CheckpointHeader, AlgoError> {
        let r = &self.raw;
        Ok(CheckpointHeader {
            env: r.get("env")?.to_string(),
            obs_dim: r.parse("obs_dim")?,
            act_dim: r.parse("act_dim")?,
            algo: r.get("algo")?.to_string(),
            dataset: r.meta.get("dataset").cloned().unwrap_or_default(),
            step: r.parse("step")?,
            reg_version: r.get("reg_version")?.to_string(),
            score_reference: r
                .meta
                .get("hyperparameters")
                .and_then(|h| serde_json::from_str::<serde_json::Value>(h).ok())
                .and_then(|h| serde_json::from_value(h.get("score_reference")?.clone()).ok()),
        })
    }

    /// Checks the metadata's `key` = `value` against axis `axis` of tensor `tensor`'s shape
    /// (before networks are built from the metadata's widths).
    pub fn check_dim(
        &self,
        key: &str,
        value: usize,
        tensor: &str,
        axis: usize,
    ) -> Result<(), AlgoError> {
        self.raw.check_dim(key, value, tensor, axis)
    }

    /// `(shape, values)` of the f32 tensor `name`; an error names it when missing.
    pub fn tensor(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>), AlgoError> {
        let st = self.raw.tensors()?;
        read_f32(&st, name)
            .ok_or_else(|| ckpt_err(&self.raw.path, format!("f32 tensor {name} is missing")))
    }

    /// Sets each of `vars` and the moments of each named optimizer (`adam.<name>.m.<param>`,
    /// `adam.<name>.v.<param>`) to the stored tensors, on `device`; an error names a missing
    /// tensor or one whose shape does not fit.
    pub fn restore(
        &self,
        vars: &[(String, Var)],
        optimizers: &[(&str, &Adam)],
        device: &Device,
    ) -> Result<(), AlgoError> {
        self.raw.restore(vars, optimizers, device)
    }

    /// Every f32 tensor by name (one pass over the file).
    pub fn tensors(&self) -> Result<HashMap<String, F32Tensor>, AlgoError> {
        let st = self.raw.tensors()?;
        Ok(st
            .names()
            .into_iter()
            .filter_map(|n| read_f32(&st, n).map(|t| (n.to_string(), t)))
            .collect())
    }
}

/// Compact JSON of a metadata value (these types always serialize).
pub(crate) fn json<T: serde::Serialize + ?Sized>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// The raw file and its parsed metadata.
struct Raw {
    path: PathBuf,
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
}

impl Raw {
    fn read(path: &Path) -> Result<Raw, AlgoError> {
        let bytes = std::fs::read(path).map_err(|source| AlgoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let (_, header) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| ckpt_err(path, format!("not a readable safetensors file ({e})")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(ckpt_err(
                path,
                format!("not a reg checkpoint (metadata key `format` is not {FORMAT:?})"),
            ));
        }
        Ok(Raw {
            path: path.to_path_buf(),
            bytes,
            meta,
        })
    }

    fn get(&self, key: &str) -> Result<&str, AlgoError> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| ckpt_err(&self.path, format!("metadata key `{key}` is missing")))
    }

    fn parse<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, AlgoError> {
        serde_json::from_str(self.get(key)?)
            .map_err(|e| ckpt_err(&self.path, format!("metadata key `{key}`: {e}")))
    }

    /// Checks the metadata's `key` = `value` against axis `axis` of tensor `tensor`'s shape.
    fn check_dim(
        &self,
        key: &str,
        value: usize,
        tensor: &str,
        axis: usize,
    ) -> Result<(), AlgoError> {
        let st = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| ckpt_err(&self.path, format!("corrupt tensor data ({e})")))?;
        let shape = st
            .tensor(tensor)
            .map_err(|_| ckpt_err(&self.path, format!("tensor {tensor} is missing")))?
            .shape()
            .to_vec();
        if shape.get(axis) != Some(&value) {
            return Err(ckpt_err(
                &self.path,
                format!("metadata key `{key}` is {value}, but tensor {tensor} has shape {shape:?}"),
            ));
        }
        Ok(())
    }

    fn info(&self) -> Result<CheckpointInfo, AlgoError> {
        if self.meta.get("algo").map(String::as_str) == Some(super::sac::ALGO) {
            return Err(ckpt_err(
                &self.path,
                "is a SAC checkpoint (written by `reg sac`), not an offline one: load its \
                 policy with `load_policy`, its metadata with `read_header`",
            ));
        }
        let config: TrainConfig = self.parse("hyperparameters")?;
        config
            .validate()
            .map_err(|e| ckpt_err(&self.path, e.to_string()))?;
        let obs_dim: usize = self.parse("obs_dim")?;
        let act_dim: usize = self.parse("act_dim")?;
        // The networks are built from these before a tensor is read: checked against the
        // stored policy first, so that a header claiming huge widths fails here rather than
        // aborting on memory.
        self.check_dim("obs_dim", obs_dim, "actor.l0.weight", 1)?;
        self.check_dim("act_dim", act_dim, "actor.log_std", 0)?;
        Ok(CheckpointInfo {
            env: self.get("env")?.to_string(),
            obs_dim,
            act_dim,
            dataset: self.get("dataset")?.to_string(),
            dataset_sha256: self.get("dataset_sha256")?.to_string(),
            step: self.parse("step")?,
            reg_version: self.get("reg_version")?.to_string(),
            config,
        })
    }

    /// The tensors, each checked to be f32 and finite (an error names the first that is not).
    fn tensors(&self) -> Result<SafeTensors<'_>, AlgoError> {
        let st = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| ckpt_err(&self.path, format!("corrupt tensor data ({e})")))?;
        let mut names = st.names();
        names.sort();
        for name in names {
            let view = st
                .tensor(name)
                .map_err(|e| ckpt_err(&self.path, format!("tensor {name}: {e}")))?;
            if view.dtype() != Dtype::F32 {
                return Err(ckpt_err(
                    &self.path,
                    format!("tensor {name} has dtype {:?}, expected F32", view.dtype()),
                ));
            }
            let bad = view
                .data()
                .chunks_exact(4)
                .filter(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite())
                .count();
            if bad > 0 {
                return Err(ckpt_err(
                    &self.path,
                    format!("tensor {name} has {bad} non-finite values (NaN or infinite)"),
                ));
            }
        }
        Ok(st)
    }

    /// See [`CheckpointFile::restore`].
    fn restore(
        &self,
        vars: &[(String, Var)],
        optimizers: &[(&str, &Adam)],
        device: &Device,
    ) -> Result<(), AlgoError> {
        let st = self.tensors()?;
        let fill = |name: &str, var: &Var| -> Result<(), AlgoError> {
            let (shape, values) = read_f32(&st, name)
                .ok_or_else(|| ckpt_err(&self.path, format!("f32 tensor {name} is missing")))?;
            if shape != var.dims() {
                return Err(ckpt_err(
                    &self.path,
                    format!(
                        "tensor {name} has shape {shape:?}, expected {:?}",
                        var.dims()
                    ),
                ));
            }
            var.set(&Tensor::from_vec(values, shape, device)?)?;
            Ok(())
        };
        for (name, var) in vars {
            fill(name, var)?;
        }
        for (opt_name, opt) in optimizers {
            for p in &opt.params {
                fill(&format!("adam.{opt_name}.m.{}", p.name), &p.m)?;
                fill(&format!("adam.{opt_name}.v.{}", p.name), &p.v)?;
            }
        }
        Ok(())
    }
}

/// `(shape, values)` of an f32 tensor, or `None` when absent or of another dtype.
fn read_f32(st: &SafeTensors<'_>, name: &str) -> Option<(Vec<usize>, Vec<f32>)> {
    let view = st.tensor(name).ok()?;
    if view.dtype() != Dtype::F32 {
        return None;
    }
    let values = view
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Some((view.shape().to_vec(), values))
}

/// Reads only the metadata of a checkpoint.
pub fn read_info(path: &Path) -> Result<CheckpointInfo, AlgoError> {
    Raw::read(path)?.info()
}

/// The policy stored in an offline (REG, IQL, BC) checkpoint, with the checkpoint's metadata.
pub fn load_gaussian_policy(path: &Path) -> Result<(CheckpointInfo, GaussianPolicy), AlgoError> {
    gaussian_policy(&Raw::read(path)?)
}

fn gaussian_policy(raw: &Raw) -> Result<(CheckpointInfo, GaussianPolicy), AlgoError> {
    let info = raw.info()?;
    let st = raw.tensors()?;
    let policy = GaussianPolicy::from_named(
        |name| read_f32(&st, name),
        &info.config,
        info.obs_dim,
        info.act_dim,
    )
    .map_err(|m| ckpt_err(&raw.path, m))?;
    Ok((info, policy))
}

/// Loads the policy of a checkpoint written by `reg train` or `reg sac`
/// (`ckpt_*.safetensors`, `final.safetensors`). Errors name the file: missing, not a
/// safetensors file, not a reg checkpoint, or tensors that do not fit the stored dims.
pub fn load_policy(path: &Path) -> Result<Box<dyn Policy>, AlgoError> {
    Ok(load_policy_with_header(path)?.1)
}

/// [`load_policy`] with the checkpoint's common metadata, from one read of the file.
/// Dispatches on the `algo` key: `sac` gives a [`TanhGaussianPolicy`], anything else the
/// offline [`GaussianPolicy`].
pub fn load_policy_with_header(
    path: &Path,
) -> Result<(CheckpointHeader, Box<dyn Policy>), AlgoError> {
    let file = CheckpointFile::open(path)?;
    let header = file.header()?;
    if header.algo == super::sac::ALGO {
        let policy = sac_policy(&file)?;
        return Ok((header, Box::new(policy)));
    }
    Ok((header, Box::new(gaussian_policy(&file.raw)?.1)))
}

/// The actor of a SAC checkpoint (tensors `actor.l<i>.{weight,bias}`, shapes from the
/// stored `hyperparameters`).
pub fn sac_policy(file: &CheckpointFile) -> Result<TanhGaussianPolicy, AlgoError> {
    let err = |message: String| AlgoError::Checkpoint {
        path: file.path().to_path_buf(),
        message,
    };
    let header = file.header()?;
    let config: SacConfig = file.parse("hyperparameters")?;
    let mut layers = Vec::new();
    let mut expect_in = header.obs_dim;
    for i in 0..=config.hidden.len() {
        let expect_out = config.hidden.get(i).copied().unwrap_or(2 * header.act_dim);
        let (ws, w) = file.tensor(&format!("actor.l{i}.weight"))?;
        let (bs, b) = file.tensor(&format!("actor.l{i}.bias"))?;
        if ws != [expect_out, expect_in] || bs != [expect_out] {
            return Err(err(format!(
                "actor.l{i}.weight has shape {ws:?} and actor.l{i}.bias {bs:?}, expected [{expect_out}, {expect_in}] and [{expect_out}]"
            )));
        }
        layers.push((w, b));
        expect_in = expect_out;
    }
    let description = format!(
        "sac tanh-gaussian policy, hidden {:?} Relu, trained online on {} ({} env steps)",
        config.hidden, header.env, header.step
    );
    TanhGaussianPolicy::new(
        layers,
        header.obs_dim,
        header.act_dim,
        (config.log_std_min, config.log_std_max),
        description,
    )
    .map_err(err)
}

/// Restores a full training state (networks, Adam moments and steps, RNG, step).
pub fn load_checkpoint(path: &Path, device: &Device) -> Result<Checkpoint, AlgoError> {
    let raw = Raw::read(path)?;
    let info = raw.info()?;
    let mut learner = Learner::new(
        info.config.clone(),
        info.obs_dim,
        info.act_dim,
        device.clone(),
    )?;
    raw.restore(
        &learner.nets.named_vars(),
        &[
            ("actor", &learner.opt.actor),
            ("value", &learner.opt.value),
            ("critic", &learner.opt.critic),
        ],
        device,
    )?;
    let [a, v, c]: [usize; 3] = raw.parse("adam_steps")?;
    learner.opt.actor.step = a;
    learner.opt.value.step = v;
    learner.opt.critic.step = c;
    learner.rng = raw.parse::<ChaCha8Rng>("rng")?;
    learner.step = info.step;
    let log_acc = raw.parse("log_acc")?;
    Ok(Checkpoint {
        info,
        learner,
        log_acc,
    })
}
