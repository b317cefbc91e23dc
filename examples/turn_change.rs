//! How much a worn sensor's turn per frame changes from one frame to the next on real motion:
//! the RMS, per axis, of the second difference of each sensor's orientation synthesized from
//! the training corpus's clean motion (rad). It is the process noise the online driver's
//! orientation filter assumes (`signals::orientation_filter::TURN_CHANGE`).
//!
//! `cargo run --release --example turn_change -- [CORPUS]`
//! (default corpus: data/train.corpus.safetensors)

use std::path::PathBuf;
use ultrapose::body::sensors::{NUM_SENSORS, SENSOR_NAMES, SensorSites};
use ultrapose::body::skeleton::Skeleton;
use ultrapose::motion_io::corpus::Corpus;
use ultrapose::signals::synthesize;

fn main() -> anyhow::Result<()> {
    let path = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| "data/train.corpus.safetensors".into());
    let corpus = Corpus::load(&path)?;
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let (mut sum, mut n) = ([0.0f64; NUM_SENSORS], [0usize; NUM_SENSORS]);
    for motion in &corpus.motions {
        let frames = synthesize(motion, skel, &sites);
        for w in frames.windows(3) {
            for s in 0..NUM_SENSORS {
                let turn = |a: usize, b: usize| w[b].ori[s] * w[a].ori[s].inverse();
                let d = turn(1, 2) * turn(0, 1).inverse();
                let d = if d.w < 0.0 { -d } else { d };
                sum[s] += d.to_scaled_axis().length_squared() as f64;
                n[s] += 1;
            }
        }
    }
    let mut all = (0.0, 0);
    for s in 0..NUM_SENSORS {
        // per axis: a third of the squared angle
        println!(
            "{:<6} {:.4} rad",
            SENSOR_NAMES[s],
            (sum[s] / n[s] as f64 / 3.0).sqrt()
        );
        all = (all.0 + sum[s], all.1 + n[s]);
    }
    println!("all    {:.4} rad", (all.0 / all.1 as f64 / 3.0).sqrt());
    Ok(())
}
