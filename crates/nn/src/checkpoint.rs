//! Checkpoints: parameters and optimiser state in one safetensors file, our
//! own small header (optimiser step counts, caller's keys) in its
//! `__metadata__`, so a resumed run continues bit-identically and the
//! weights open in PyTorch (`safetensors.torch.load_file`).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::{Adam, CheckpointError, Float, Parameters};

/// Metadata key naming the writer of a checkpoint.
pub const FORMAT_KEY: &str = "format";
/// Value of [`FORMAT_KEY`] in the files this crate writes.
pub const FORMAT: &str = "batchrl-nn/1";

#[derive(Clone, Debug, PartialEq)]
struct Stored {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

/// A set of named tensors and string metadata, saved and loaded as one
/// safetensors file.
///
/// Network tensors are stored as `"{prefix}.{tensor name}"` (e.g.
/// `"actor.0.weight"`, `[out, in]` as in PyTorch); Adam moments as
/// `"{prefix}.{tensor name}.exp_avg"` / `".exp_avg_sq"` with the step count in
/// metadata `"{prefix}.step"`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Stored>,
    metadata: BTreeMap<String, String>,
}

fn encode<T: Float>(values: &[T]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(values.len() * T::BYTES);
    values.iter().for_each(|v| v.write_le(&mut bytes));
    bytes
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    fn insert<T: Float>(&mut self, name: String, shape: Vec<usize>, values: &[T]) {
        let bytes = encode(values);
        self.tensors.insert(
            name,
            Stored {
                dtype: T::DTYPE,
                shape,
                bytes,
            },
        );
    }

    /// Stores every parameter of `net` under `prefix`.
    pub fn insert_params<T: Float>(&mut self, prefix: &str, net: &impl Parameters<T>) {
        for i in 0..net.num_tensors() {
            self.insert(
                format!("{prefix}.{}", net.tensor_name(i)),
                net.tensor_shape(i),
                net.tensor(i),
            );
        }
    }

    /// Stores the state of `adam`, the optimiser of `net`, under `prefix`.
    ///
    /// # Panics
    /// If `adam` was not created for `net`'s layout.
    pub fn insert_adam<T: Float>(
        &mut self,
        prefix: &str,
        adam: &Adam<T>,
        net: &impl Parameters<T>,
    ) {
        assert_eq!(
            adam.first_moments().len(),
            net.num_tensors(),
            "optimiser built for another network"
        );
        for i in 0..net.num_tensors() {
            let name = format!("{prefix}.{}", net.tensor_name(i));
            self.insert(
                format!("{name}.exp_avg"),
                net.tensor_shape(i),
                &adam.first_moments()[i],
            );
            self.insert(
                format!("{name}.exp_avg_sq"),
                net.tensor_shape(i),
                &adam.second_moments()[i],
            );
        }
        self.set_metadata(format!("{prefix}.step"), adam.steps().to_string());
    }

    /// Sets a metadata entry.
    pub fn set_metadata(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.metadata.insert(key.into(), value.into());
    }

    /// A metadata entry.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// Names of the stored tensors, sorted.
    pub fn tensor_names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    fn read<T: Float>(&self, name: &str, shape: &[usize]) -> Result<Vec<T>, CheckpointError> {
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| CheckpointError::MissingTensor(name.to_string()))?;
        if t.dtype != T::DTYPE {
            return Err(CheckpointError::Dtype {
                name: name.to_string(),
                expected: T::DTYPE,
                actual: t.dtype,
            });
        }
        if t.shape != shape {
            return Err(CheckpointError::Shape {
                name: name.to_string(),
                expected: shape.to_vec(),
                actual: t.shape.clone(),
            });
        }
        Ok(t.bytes.chunks_exact(T::BYTES).map(T::read_le).collect())
    }

    fn read_all<T: Float>(
        &self,
        prefix: &str,
        suffix: &str,
        net: &impl Parameters<T>,
    ) -> Result<Vec<Vec<T>>, CheckpointError> {
        (0..net.num_tensors())
            .map(|i| {
                self.read(
                    &format!("{prefix}.{}{suffix}", net.tensor_name(i)),
                    &net.tensor_shape(i),
                )
            })
            .collect()
    }

    /// Overwrites every parameter of `net` with the tensors stored under
    /// `prefix`; on error `net` is left unchanged.
    pub fn restore_params<T: Float>(
        &self,
        prefix: &str,
        net: &mut impl Parameters<T>,
    ) -> Result<(), CheckpointError> {
        let values = self.read_all(prefix, "", net)?;
        for (i, v) in values.iter().enumerate() {
            net.tensor_mut(i).0.copy_from_slice(v);
        }
        Ok(())
    }

    /// Restores the optimiser state of `net` stored under `prefix` into
    /// `adam` (whose hyperparameters are kept); on error `adam` is left unchanged.
    pub fn restore_adam<T: Float>(
        &self,
        prefix: &str,
        adam: &mut Adam<T>,
        net: &impl Parameters<T>,
    ) -> Result<(), CheckpointError> {
        let key = format!("{prefix}.step");
        let step = self
            .metadata(&key)
            .ok_or_else(|| CheckpointError::Metadata {
                key: key.clone(),
                problem: "missing".into(),
            })?
            .parse::<u64>()
            .map_err(|e| CheckpointError::Metadata {
                key: key.clone(),
                problem: e.to_string(),
            })?;
        let m = self.read_all(prefix, ".exp_avg", net)?;
        let v = self.read_all(prefix, ".exp_avg_sq", net)?;
        adam.restore(step, m, v);
        Ok(())
    }

    /// The checkpoint as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        let mut views = Vec::with_capacity(self.tensors.len());
        for (name, t) in &self.tensors {
            views.push((
                name.as_str(),
                TensorView::new(t.dtype, t.shape.clone(), &t.bytes)?,
            ));
        }
        let mut metadata: HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        metadata.insert(FORMAT_KEY.into(), FORMAT.into());
        let mut bytes = safetensors::serialize(views, Some(metadata))?;
        canonicalise_header(&mut bytes);
        Ok(bytes)
    }

    /// Parses safetensors bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CheckpointError> {
        let file = SafeTensors::deserialize(bytes)?;
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let metadata = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        let tensors = file
            .tensors()
            .into_iter()
            .map(|(name, view)| {
                let stored = Stored {
                    dtype: view.dtype(),
                    shape: view.shape().to_vec(),
                    bytes: view.data().to_vec(),
                };
                (name, stored)
            })
            .collect();
        Ok(Self { tensors, metadata })
    }

    /// Writes the checkpoint to `path` (through a temporary file renamed into
    /// place, so a crash never leaves a truncated checkpoint; a failed write,
    /// a full disk's, removes the temporary file and keeps the old checkpoint).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CheckpointError> {
        let path = path.as_ref();
        let bytes = self.to_bytes()?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let result = std::fs::write(&tmp, &bytes).and_then(|()| std::fs::rename(&tmp, path));
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result.map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a checkpoint from `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, CheckpointError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::rng;
    use crate::{Activation, AdamConfig, Matrix, Mlp, MlpBuilder, loss::mse_grad};

    fn net() -> Mlp<f32> {
        MlpBuilder::paper_default(&[4, 2], 2, Activation::ScaledTanh(2.0))
            .build(&mut rng(9))
            .unwrap()
    }

    fn train_step(net: &mut Mlp<f32>, adam: &mut Adam<f32>, x: &Matrix<f32>, a: &Matrix<f32>) {
        let target = Matrix::from_fn(x.rows(), 2, |i, j| ((i + j) % 3) as f32 * 0.5 - 0.5);
        let mut grad = Matrix::zeros(0, 0);
        mse_grad(net.forward(&[x, a]), &target, &mut grad);
        net.backward(&grad);
        adam.step(net);
    }

    #[test]
    fn a_failed_save_leaves_no_temporary_file() {
        // A directory where the checkpoint should go: the rename fails, as a
        // full disk's write would, and the temporary file must not stay.
        let dir = std::env::temp_dir().join(format!("ckpt-failed-save-{}", std::process::id()));
        let target = dir.join("run.ckpt");
        std::fs::create_dir_all(target.join("occupied")).unwrap();
        let mut ckpt = Checkpoint::new();
        ckpt.insert_params("net", &net());
        assert!(ckpt.save(&target).is_err());
        assert!(
            !dir.join("run.ckpt.tmp").exists(),
            "the temporary file stayed"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn save_load_gives_identical_outputs_and_next_update() {
        let x = Matrix::from_fn(8, 4, |i, j| (i as f32 - j as f32) * 0.1);
        let a = Matrix::from_fn(8, 2, |i, j| (i * j) as f32 * 0.05);
        let mut original = net();
        let mut adam = Adam::new(&original, AdamConfig::default().weight_decay(1e-2));
        for _ in 0..3 {
            train_step(&mut original, &mut adam, &x, &a);
        }
        let mut ckpt = Checkpoint::new();
        ckpt.insert_params("actor", &original);
        ckpt.insert_adam("actor_opt", &adam, &original);
        ckpt.set_metadata("iteration", "3");
        let dir = std::env::temp_dir().join(format!("nn-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ckpt.safetensors");
        ckpt.save(&path).unwrap();

        let loaded = Checkpoint::load(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(loaded.metadata("iteration"), Some("3"));
        assert_eq!(loaded.metadata(FORMAT_KEY), Some(FORMAT));
        let mut resumed = MlpBuilder::paper_default(&[4, 2], 2, Activation::ScaledTanh(2.0))
            .build::<f32, _>(&mut rng(99))
            .unwrap();
        let mut resumed_adam = Adam::new(&resumed, AdamConfig::default().weight_decay(1e-2));
        loaded.restore_params("actor", &mut resumed).unwrap();
        loaded
            .restore_adam("actor_opt", &mut resumed_adam, &resumed)
            .unwrap();
        assert_eq!(resumed.forward(&[&x, &a]), original.forward(&[&x, &a]));
        assert_eq!(resumed_adam, adam);
        train_step(&mut original, &mut adam, &x, &a);
        train_step(&mut resumed, &mut resumed_adam, &x, &a);
        for i in 0..original.num_tensors() {
            let (p, q) = (original.tensor(i), resumed.tensor(i));
            assert!(p.iter().zip(q).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn bad_files_give_typed_errors() {
        let missing = Checkpoint::load("/nonexistent/ckpt.safetensors");
        assert!(matches!(missing, Err(CheckpointError::Io { .. })));
        assert!(matches!(
            Checkpoint::from_bytes(b"garbage!"),
            Err(CheckpointError::Format(_))
        ));
        let mut ckpt = Checkpoint::new();
        ckpt.insert_params("net", &net());
        let mut bytes = ckpt.to_bytes().unwrap();
        bytes.truncate(bytes.len() - 3);
        assert!(matches!(
            Checkpoint::from_bytes(&bytes),
            Err(CheckpointError::Format(_))
        ));
        let good = Checkpoint::from_bytes(&ckpt.to_bytes().unwrap()).unwrap();
        let mut other = net();
        assert!(matches!(
            good.restore_params("actor", &mut other),
            Err(CheckpointError::MissingTensor(_))
        ));
        let mut wide = MlpBuilder::paper_default(&[5, 2], 2, Activation::Identity)
            .build::<f32, _>(&mut rng(1))
            .unwrap();
        let before = wide.clone();
        assert!(matches!(
            good.restore_params("net", &mut wide),
            Err(CheckpointError::Shape { .. })
        ));
        assert_eq!(wide, before);
        let mut net64 = MlpBuilder::paper_default(&[4, 2], 2, Activation::Identity)
            .build::<f64, _>(&mut rng(1))
            .unwrap();
        assert!(matches!(
            good.restore_params("net", &mut net64),
            Err(CheckpointError::Dtype { .. })
        ));
        let mut adam = Adam::new(&other, AdamConfig::default());
        assert!(matches!(
            good.restore_adam("net", &mut adam, &other),
            Err(CheckpointError::Metadata { .. })
        ));
    }
}

/// Rewrites the JSON header of safetensors `bytes` with its keys sorted.
/// `safetensors::serialize` takes the metadata as a `HashMap`, whose order
/// changes from map to map; sorting makes the same checkpoint the same bytes.
/// The compact JSON has the same length whatever the order, so the data offsets
/// stand (the header is padded with spaces to its original length).
fn canonicalise_header(bytes: &mut [u8]) {
    let len = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header = &bytes[8..8 + len];
    let value: serde_json::Value =
        serde_json::from_slice(header).expect("safetensors wrote valid JSON");
    let mut sorted = serde_json::to_vec(&value).expect("JSON serialises");
    assert!(
        sorted.len() <= len,
        "the canonical header is no longer than safetensors'"
    );
    sorted.resize(len, b' ');
    bytes[8..8 + len].copy_from_slice(&sorted);
}

#[cfg(test)]
mod canonical_tests {
    use super::*;

    #[test]
    fn the_same_checkpoint_is_the_same_bytes() {
        let build = || {
            let mut c = Checkpoint::new();
            for k in ["b", "a", "z", "m", "x.step", "rng"] {
                c.set_metadata(k, format!("value of {k}"));
            }
            c.to_bytes().unwrap()
        };
        let first = build();
        for _ in 0..10 {
            assert_eq!(build(), first);
        }
        let back = Checkpoint::from_bytes(&first).unwrap();
        assert_eq!(back.metadata("z"), Some("value of z"));
    }
}
