//! Runs a training-step model from Rust: parameters and Adam state live in ONNX Runtime values
//! that each step's outputs replace (no copies back to Rust between steps).

use std::collections::HashMap;

use ort::value::DynValue;

use super::autodiff::{adam_names, Adam, LOSS, LR, STEP};
use super::graph::{Graph, ParamValue, Tensor};
use super::nchwc::Kernels;
use super::runtime::{read_f32, tensor_f32, Model, SessionOptions};
use super::Error;
use crate::nn::Result;

/// A training session over a subset of a graph's parameters.
pub struct Trainer {
    model: Model,
    kernels: Kernels,
    trainable: Vec<String>,
    state: HashMap<String, DynValue>,
    step: u64,
    /// The learning rate fed to the next step.
    pub lr: f32,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("trainable", &self.trainable.len())
            .field("step", &self.step)
            .finish()
    }
}

impl Trainer {
    /// Builds the training model of `loss` over `trainable` and loads it, with the parameters'
    /// current values and zero Adam state.
    pub fn new(
        g: &Graph,
        loss: Tensor,
        trainable: &[Tensor],
        adam: Adam,
        lr: f32,
        opts: &SessionOptions,
    ) -> Result<Self> {
        let kernels = match opts.kernels {
            Some(k) => k,
            None => Kernels::from_env()?,
        };
        let proto = super::nchwc::training_model(g, loss, trainable, adam, kernels)?;
        let model = Model::load(&proto.to_bytes(), opts)?;
        let mut state = HashMap::new();
        let mut names = Vec::new();
        for &p in trainable {
            let name = g.name(p).to_string();
            let v = g
                .value(p)
                .ok_or_else(|| super::graph_err("Trainer", format!("{name} has no value")))?;
            let [m, vv, ..] = adam_names(&name);
            let n = v.data.len();
            state.insert(name.clone(), tensor_f32(&v.shape, v.data.clone())?);
            state.insert(m, tensor_f32(&v.shape, vec![0.0; n])?);
            state.insert(vv, tensor_f32(&v.shape, vec![0.0; n])?);
            names.push(name);
        }
        Ok(Trainer {
            model,
            kernels,
            trainable: names,
            state,
            step: 0,
            lr,
        })
    }

    /// The kernels the training step runs on.
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One Adam step on a batch (named graph inputs); returns the loss before the update.
    pub fn step(&mut self, batch: &[(&str, &DynValue)]) -> Result<f32> {
        let t = tensor_f32(&[], vec![(self.step + 1) as f32])?;
        let lr = tensor_f32(&[], vec![self.lr])?;
        let mut inputs: Vec<(String, &DynValue)> =
            batch.iter().map(|(n, v)| (n.to_string(), *v)).collect();
        for (k, v) in &self.state {
            inputs.push((k.clone(), v));
        }
        inputs.push((STEP.to_string(), &t));
        inputs.push((LR.to_string(), &lr));
        let mut out = self.model.run(inputs)?;
        for name in &self.trainable {
            let [m, v, p_new, m_new, v_new, _] = adam_names(name);
            for (old, new) in [(name.clone(), p_new), (m, m_new), (v, v_new)] {
                let val = out.remove(&new).ok_or_else(|| Error::UnknownName {
                    what: "output".into(),
                    name: new.clone(),
                    known: "the training model's outputs".into(),
                })?;
                self.state.insert(old, val);
            }
        }
        self.step += 1;
        let loss = out
            .get(LOSS)
            .ok_or_else(|| super::graph_err("Trainer", "no loss output"))?;
        let (_, l) = read_f32(loss)?;
        Ok(l.first().copied().unwrap_or(f32::NAN))
    }

    /// The current value of a trainable parameter (a copy).
    pub fn param(&self, name: &str) -> Result<ParamValue> {
        let v = self
            .state
            .get(name)
            .filter(|_| self.trainable.iter().any(|n| n == name))
            .ok_or_else(|| Error::UnknownName {
                what: "trainable parameter".into(),
                name: name.into(),
                known: self.trainable.join(", "),
            })?;
        let (shape, data) = read_f32(v)?;
        Ok(ParamValue { shape, data })
    }

    /// The whole optimiser state, for a checkpoint: every trainable parameter and its Adam
    /// moments, by the training model's input names (`NAME`, `adam_m.NAME`, `adam_v.NAME`),
    /// in a fixed order, and the number of steps taken.
    pub fn export_state(&self) -> Result<(Vec<(String, ParamValue)>, u64)> {
        let mut out = Vec::with_capacity(3 * self.trainable.len());
        for name in &self.trainable {
            let [m, v, ..] = adam_names(name);
            for key in [name.clone(), m, v] {
                let val = self.state.get(&key).ok_or_else(|| {
                    super::graph_err("Trainer::export_state", format!("{key} missing"))
                })?;
                let (shape, data) = read_f32(val)?;
                out.push((key, ParamValue { shape, data }));
            }
        }
        Ok((out, self.step))
    }

    /// Restores what [`Trainer::export_state`] gave: every tensor must be present with the
    /// shape this trainer has (a state of another architecture is refused, naming the tensor).
    pub fn import_state(
        &mut self,
        tensors: &HashMap<String, ParamValue>,
        steps: u64,
    ) -> Result<()> {
        let mut fresh = HashMap::with_capacity(self.state.len());
        for name in &self.trainable {
            let [m, v, ..] = adam_names(name);
            for key in [name.clone(), m, v] {
                let cur = self.state.get(&key).ok_or_else(|| {
                    super::graph_err("Trainer::import_state", format!("{key} missing"))
                })?;
                let (shape, _) = read_f32(cur)?;
                let t = tensors.get(&key).ok_or_else(|| Error::UnknownName {
                    what: "optimiser state tensor".into(),
                    name: key.clone(),
                    known: "the checkpoint's tensors (it was written for another network)".into(),
                })?;
                if t.shape != shape || t.data.len() != shape.iter().product::<usize>() {
                    return Err(Error::InputShape {
                        name: key.clone(),
                        expected: format!("{shape:?} (this network)"),
                        got: format!("{:?} (the checkpoint's)", t.shape),
                    });
                }
                fresh.insert(key, tensor_f32(&t.shape, t.data.clone())?);
            }
        }
        self.state = fresh;
        self.step = steps;
        Ok(())
    }

    /// Copies the trained values back into the graph's parameters.
    pub fn write_back(&self, g: &mut Graph) -> Result<()> {
        for name in &self.trainable {
            let p = g
                .find(name)
                .ok_or_else(|| super::graph_err("write_back", format!("{name} not in graph")))?;
            g.set_value(p, self.param(name)?)?;
        }
        Ok(())
    }
}
