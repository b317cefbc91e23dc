//! Adam with L2 weight decay and global gradient clipping, its state saved beside the checkpoint.

use crate::poser::model::{LoadedModel, widened};
use candle_core::{Device, Result, Tensor, Var};
use std::collections::HashMap;

/// Adam with L2 weight decay, with state that can be saved and resumed.
pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    pub step: usize,
    pub lr: f64,
    pub weight_decay: f64,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    pub fn new(model: &LoadedModel, lr: f64, weight_decay: f64) -> Result<Self> {
        let mut vars: Vec<(String, Var)> = model
            .varmap
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().detach().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            step: 0,
            lr,
            weight_decay,
        })
    }

    /// One update with the gradients clipped to a global norm of `clip`; returns the norm.
    pub fn update(&mut self, grads: &candle_core::backprop::GradStore, clip: f64) -> Result<f64> {
        let mut sq = 0.0f64;
        for (_, var) in &self.vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
        }
        let norm = sq.sqrt();
        let scale = if norm > clip { clip / norm } else { 1.0 };
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - Self::B1.powi(t), 1.0 - Self::B2.powi(t));
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // detached: arithmetic on a variable is recorded for autograd, and a moment built
            // from recorded ops would keep every earlier step's graph alive
            let w = var.as_tensor().detach();
            let g = ((g.detach() * scale)? + (&w * self.weight_decay)?)?;
            self.m[i] = ((&self.m[i] * Self::B1)? + (&g * (1.0 - Self::B1))?)?.detach();
            self.v[i] = ((&self.v[i] * Self::B2)? + (g.sqr()? * (1.0 - Self::B2))?)?.detach();
            let mhat = (&self.m[i] / c1)?;
            let denom = ((&self.v[i] / c2)?.sqrt()? + Self::EPS)?;
            var.set(&(w - (mhat / denom)? * self.lr)?.detach())?;
        }
        // the inference kernels' packed copies of these weights are stale now
        crate::poser::model::kernels::weights_changed();
        Ok(norm)
    }

    pub fn save(&self, path: &std::path::Path) -> std::result::Result<(), super::TrainError> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        map.insert(
            "step".into(),
            Tensor::new(&[self.step as u32], &Device::Cpu)?,
        );
        crate::poser::model::replace_file(path, |tmp| {
            candle_core::safetensors::save(&map, tmp)
                .map_err(|e| std::io::Error::other(e.to_string()))
        })?;
        Ok(())
    }

    pub fn load(&mut self, path: &std::path::Path) -> std::result::Result<(), super::TrainError> {
        let map = candle_core::safetensors::load(path, &Device::Cpu)?;
        for (i, (name, _)) in self.vars.iter().enumerate() {
            if let (Some(m), Some(v)) =
                (map.get(&format!("m.{name}")), map.get(&format!("v.{name}")))
            {
                self.m[i] = widened(m.clone(), self.m[i].dims())?;
                self.v[i] = widened(v.clone(), self.v[i].dims())?;
            }
        }
        if let Some(s) = map.get("step") {
            self.step = s.to_vec1::<u32>()?[0] as usize;
        }
        Ok(())
    }
}
