//! The evaluation report: one row per sequence and the unweighted mean over sequences, printed as
//! a table and written as JSON.

use super::metrics::SequenceMetrics;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// What was evaluated and how (model, sampler, steps, λ, noise, seed).
    pub settings: serde_json::Value,
    pub units: String,
    pub rows: Vec<SequenceMetrics>,
    pub mean: SequenceMetrics,
    /// Inference time per frame, ms (one core unless said otherwise).
    pub ms_per_frame: Option<f64>,
    /// What physics says of each recording's motion (`ultrapose metrics`; recordings without
    /// ground truth have only this).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plausibility: Vec<super::plausibility::PlausibilityRow>,
}

pub const UNITS: &str = "SIP and angle error in degrees, JPE in cm, jitter in km/s³ (the unit of the paper's tables), TE@2m/5m in m, UWB violation in cm";

fn mean_of(rows: &[SequenceMetrics], f: impl Fn(&SequenceMetrics) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rows.iter().filter_map(f).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The unweighted mean over the rows that have per-joint figures.
fn mean_per_joint(rows: &[SequenceMetrics], f: impl Fn(&SequenceMetrics) -> &Vec<f64>) -> Vec<f64> {
    let with: Vec<&Vec<f64>> = rows.iter().map(&f).filter(|v| !v.is_empty()).collect();
    let Some(first) = with.first() else {
        return Vec::new();
    };
    (0..first.len())
        .map(|j| with.iter().map(|v| v[j]).sum::<f64>() / with.len() as f64)
        .collect()
}

impl EvalReport {
    pub fn new(
        settings: serde_json::Value,
        rows: Vec<SequenceMetrics>,
        ms_per_frame: Option<f64>,
    ) -> Self {
        let m = |f: fn(&SequenceMetrics) -> f64| mean_of(&rows, |r| Some(f(r))).unwrap_or(0.0);
        let mean = SequenceMetrics {
            name: "mean".into(),
            frames: rows.iter().map(|r| r.frames).sum(),
            sip_deg: m(|r| r.sip_deg),
            angle_deg: m(|r| r.angle_deg),
            jpe_cm: m(|r| r.jpe_cm),
            jitter: m(|r| r.jitter),
            jitter_gt: m(|r| r.jitter_gt),
            te_2m: mean_of(&rows, |r| r.te_2m),
            te_5m: mean_of(&rows, |r| r.te_5m),
            uwb_violation_mean_cm: mean_of(&rows, |r| r.uwb_violation_mean_cm),
            uwb_violation_max_cm: mean_of(&rows, |r| r.uwb_violation_max_cm),
            joint_cm: mean_per_joint(&rows, |r| &r.joint_cm),
            joint_deg: mean_per_joint(&rows, |r| &r.joint_deg),
            // sequences of different lengths: no mean curve
            jpe_by_minute_cm: Vec::new(),
        };
        EvalReport {
            settings,
            units: UNITS.into(),
            rows,
            mean,
            ms_per_frame,
            plausibility: Vec::new(),
        }
    }

    /// A line per sequence longer than a minute: its JPE minute by minute (empty where none is).
    pub fn minute_lines(&self) -> String {
        self.rows
            .iter()
            .filter(|r| !r.jpe_by_minute_cm.is_empty())
            .map(|r| {
                let curve: Vec<String> = r
                    .jpe_by_minute_cm
                    .iter()
                    .map(|v| format!("{v:.2}"))
                    .collect();
                format!("{}: JPE by minute (cm): {}\n", r.name, curve.join(" "))
            })
            .collect()
    }

    /// The mean's errors joint by joint, worst position error first: where the error sits (no
    /// sensor measures the hips, spine or shoulders).
    pub fn joint_table(&self) -> String {
        use crate::body::skeleton::JOINT_NAMES;
        use std::fmt::Write;
        let (cm, deg) = (&self.mean.joint_cm, &self.mean.joint_deg);
        let mut order: Vec<usize> = (0..cm.len().min(deg.len())).collect();
        order.sort_by(|&a, &b| cm[b].total_cmp(&cm[a]));
        let mut s = format!("{:<16} {:>8} {:>9}\n", "joint", "JPE cm", "angle°");
        for j in order {
            let sip = if super::metrics::SIP_JOINTS.contains(&j) {
                "  (SIP)"
            } else {
                ""
            };
            writeln!(
                s,
                "{:<16} {:>8.2} {:>9.2}{sip}",
                JOINT_NAMES[j], cm[j], deg[j]
            )
            .ok();
        }
        s
    }

    pub fn table(&self, all_rows: bool) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        writeln!(
            s,
            "{:<44} {:>6} {:>7} {:>7} {:>7} {:>8} {:>8} {:>6} {:>6} {:>7} {:>7}",
            "sequence",
            "frames",
            "SIP°",
            "angle°",
            "JPE cm",
            "jitter",
            "jit GT",
            "TE@2m",
            "TE@5m",
            "UWB cm",
            "max cm"
        )
        .ok();
        let row = |s: &mut String, r: &SequenceMetrics| {
            let name: String = r.name.chars().take(44).collect();
            writeln!(
                s,
                "{:<44} {:>6} {:>7.2} {:>7.2} {:>7.2} {:>8.3} {:>8.3} {:>6} {:>6} {:>7} {:>7}",
                name,
                r.frames,
                r.sip_deg,
                r.angle_deg,
                r.jpe_cm,
                r.jitter,
                r.jitter_gt,
                opt(r.te_2m, 3),
                opt(r.te_5m, 3),
                opt(r.uwb_violation_mean_cm, 2),
                opt(r.uwb_violation_max_cm, 1)
            )
            .ok();
        };
        if all_rows {
            for r in &self.rows {
                row(&mut s, r);
            }
        }
        row(&mut s, &self.mean);
        writeln!(
            s,
            "({} sequences; {}; jitter in km/s³ as in the paper)",
            self.rows.len(),
            if let Some(ms) = self.ms_per_frame {
                format!("{ms:.2} ms/frame")
            } else {
                "no timing".into()
            }
        )
        .ok();
        s
    }
}
