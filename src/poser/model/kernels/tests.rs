//! Every kernel path against plain products and double-precision LSTM steps.

use super::*;

#[test]
fn the_projection_kernel_matches_a_plain_product() {
    // 70 outputs (a padded block), 9 inputs, every row count through two tiles and a tail
    let (out, inp) = (70usize, 9usize);
    let w: Vec<f32> = (0..out * inp)
        .map(|i| ((i * 31 % 97) as f32 - 48.0) / 50.0)
        .collect();
    let bias: Vec<f32> = (0..out).map(|i| i as f32 / 10.0).collect();
    // packed from its transpose's view: the same matrix
    let wt: Vec<f32> = (0..inp * out)
        .map(|i| w[(i % out) * inp + i / out])
        .collect();
    let packed = Packed::from_fn(out, inp, |o, i| wt[i * out + o]);
    for rows in 1..=25usize {
        let x: Vec<f32> = (0..rows * inp)
            .map(|i| ((i * 17 % 23) as f32 - 11.0) / 7.0)
            .collect();
        let product =
            |r: usize, o: usize| -> f32 { (0..inp).map(|k| x[r * inp + k] * w[o * inp + k]).sum() };
        for isa in Isa::available().into_iter().filter(|isa| isa.projects()) {
            let mut y = vec![f32::NAN; rows * out];
            project(isa, &packed, &bias, &x, &mut y);
            // and added to what is there
            let mut sum: Vec<f32> = (0..rows * out).map(|i| i as f32).collect();
            project_add(isa, &packed, &x, &mut sum);
            for r in 0..rows {
                for o in 0..out {
                    let (got, want) = (y[r * out + o], bias[o] + product(r, o));
                    assert!((got - want).abs() < 1e-5, "{isa:?} {rows} rows ({r}, {o})");
                    let (got, want) = (sum[r * out + o], (r * out + o) as f32 + product(r, o));
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{isa:?} {rows} rows, added ({r}, {o})"
                    );
                }
            }
        }
    }
}

#[test]
fn every_path_computes_the_same_matrix_vector_product() {
    // 7 rows (a tail of rows) × 37 columns (a tail of columns)
    let (rows, cols) = (7usize, 37usize);
    let w: Vec<f32> = (0..rows * cols)
        .map(|i| ((i * 29 % 83) as f32 - 41.0) / 40.0)
        .collect();
    let x: Vec<f32> = (0..cols).map(|i| (i as f32 - 18.0) / 9.0).collect();
    for isa in Isa::available() {
        let mut y: Vec<f32> = (0..rows).map(|r| r as f32).collect();
        matvec(isa, &w, &x, &mut y);
        for (r, got) in y.iter().enumerate() {
            let want = r as f32 + (0..cols).map(|c| w[r * cols + c] * x[c]).sum::<f32>();
            assert!(
                (got - want).abs() < 1e-4,
                "{isa:?} row {r}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn fast_exp_is_exp_to_single_precision() {
    // over the range the gates see (|x| ≤ 80; below, results approach the subnormals)
    for i in -1830..=1830 {
        let x = i as f32 * 0.0437;
        let (got, want) = (fast_exp(x) as f64, (x as f64).exp());
        assert!(
            (got - want).abs() <= 5e-6 * want,
            "exp({x}): {got} vs {want}"
        );
    }
}

#[test]
fn half_precision_weights_give_the_step_to_their_rounding() {
    let paths: Vec<Isa> = Isa::available()
        .into_iter()
        .filter(|&isa| Recurrent::half_on(isa))
        .collect();
    if paths.is_empty() {
        eprintln!("skipped: this CPU has no F16C (or ULTRAPOSE_HALF_WEIGHTS=0)");
        return;
    }
    for isa in paths {
        // 256 columns as the compact model's (with a tail of rows and columns besides)
        for hid in [256, 13] {
            let w: Vec<f32> = (0..4 * hid * hid)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) / 800.0)
                .collect();
            let h0: Vec<f32> = (0..hid)
                .map(|i| ((i * 7 % 23) as f32 - 11.0) / 11.0)
                .collect();
            let g0: Vec<f32> = (0..4 * hid)
                .map(|i| ((i * 13 % 29) as f32 - 14.0) / 9.0)
                .collect();
            let c0: Vec<f32> = (0..hid).map(|i| (i as f32 - 3.0) / (hid as f32)).collect();
            let run = |w: Recurrent| {
                let (mut g, mut h, mut c) = (g0.clone(), h0.clone(), c0.clone());
                lstm_step(isa, w, &mut g, &mut h, &mut c, false);
                (h, c)
            };
            let (want_h, want_c) = run(Recurrent::F32(&w));
            let half = to_half(&w, hid);
            let (h, c) = run(Recurrent::F16(&half));
            // each weight rounds by at most 2⁻¹¹ of itself: the pre-activations move by at most
            // 2⁻¹¹ Σ|w·h|, and the gates pass that on at slope ≤ 1
            let bound = (0..4 * hid)
                .map(|r| {
                    (0..hid)
                        .map(|k| (w[r * hid + k] * h0[k]).abs())
                        .sum::<f32>()
                })
                .fold(0.0f32, f32::max)
                / 2048.0;
            for j in 0..hid {
                assert!(
                    (h[j] - want_h[j]).abs() <= 2.0 * bound,
                    "h[{j}] {} vs {}",
                    h[j],
                    want_h[j]
                );
                assert!(
                    (c[j] - want_c[j]).abs() <= 2.0 * bound,
                    "c[{j}] {} vs {}",
                    c[j],
                    want_c[j]
                );
            }
        }
    }
}

#[test]
fn every_path_computes_the_same_step() {
    // a shape with row and column tails (13 columns, 4·13 rows)
    let hid = 13;
    let w: Vec<f32> = (0..4 * hid * hid)
        .map(|i| ((i * 37 % 101) as f32 - 50.0) / 80.0)
        .collect();
    let h0: Vec<f32> = (0..hid).map(|i| (i as f32 - 6.0) / 7.0).collect();
    let g0: Vec<f32> = (0..4 * hid)
        .map(|i| ((i * 13 % 29) as f32 - 14.0) / 9.0)
        .collect();
    let c0: Vec<f32> = (0..hid).map(|i| (i as f32 - 3.0) / 5.0).collect();
    // the plain double-precision step
    let mut want_c = vec![0.0f32; hid];
    let mut want_h = vec![0.0f32; hid];
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let pre: Vec<f64> = (0..4 * hid)
        .map(|r| {
            g0[r] as f64
                + (0..hid)
                    .map(|k| w[r * hid + k] as f64 * h0[k] as f64)
                    .sum::<f64>()
        })
        .collect();
    for j in 0..hid {
        let (i, f, g, o) = (
            sig(pre[j]),
            sig(pre[hid + j]),
            pre[2 * hid + j].tanh(),
            sig(pre[3 * hid + j]),
        );
        let c = f * c0[j] as f64 + i * g;
        want_c[j] = c as f32;
        want_h[j] = (o * c.tanh()) as f32;
    }
    for isa in Isa::available() {
        let (mut g, mut h, mut c) = (g0.clone(), h0.clone(), c0.clone());
        lstm_step(isa, Recurrent::F32(&w), &mut g, &mut h, &mut c, false);
        for j in 0..hid {
            assert!(
                (h[j] - want_h[j]).abs() < 1e-5,
                "{isa:?} h[{j}]: {} vs {}",
                h[j],
                want_h[j]
            );
            assert!(
                (c[j] - want_c[j]).abs() < 1e-5,
                "{isa:?} c[{j}]: {} vs {}",
                c[j],
                want_c[j]
            );
        }
    }
}
