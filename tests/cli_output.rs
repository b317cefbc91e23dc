//! What `info`, `metrics` and `eval` print on the bundled demo and a fixture clip, and the
//! results report written from its JSON: moving code behind the commands must not change what
//! users read. `info`, `metrics` and the report read stored values and must give the same bytes;
//! `eval` runs the poser, whose kernels differ by CPU (summation order), so its figures may
//! differ in their last digit, and its time per frame differs from run to run. After a deliberate
//! change of the output, write the new files with the commands in `tests/data/cli/README.md`
//! (the report: the command at the top of `docs/results.md`).

mod common;

use std::path::Path;

fn stdout(args: &[&str]) -> String {
    common::ultrapose_in(None, args)
}

fn expected(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/cli")
        .join(name);
    std::fs::read_to_string(&path).unwrap()
}

/// The measured time per frame, which differs from run to run, as `T`.
fn without_timing(text: &str) -> String {
    text.lines()
        .map(|l| match l.find(" ms/frame") {
            Some(end) => {
                let start = l[..end].rfind(' ').map_or(0, |s| s + 1);
                format!("{}T{}\n", &l[..start], &l[end..])
            }
            None => format!("{l}\n"),
        })
        .collect()
}

#[test]
fn info_metrics_and_eval_print_what_they_printed() {
    assert_eq!(
        stdout(&["info", "recordings/demo.mcap"]),
        expected("info.txt")
    );
    assert_eq!(
        stdout(&["metrics", "recordings/demo.mcap"]),
        expected("metrics.txt")
    );
    let eval = stdout(&[
        "eval",
        "--clips",
        "tests/data/motion/cmu/bvh_iclone/06/06_01.bvh.gz",
    ]);
    let (got, want) = (without_timing(&eval), expected("eval.txt"));
    assert_eq!(got.lines().count(), want.lines().count(), "{got}");
    for (g, w) in got.lines().zip(want.lines()) {
        let (gw, ww): (Vec<&str>, Vec<&str>) = (
            g.split_whitespace().collect(),
            w.split_whitespace().collect(),
        );
        assert_eq!(gw.len(), ww.len(), "{g}\nvs\n{w}");
        for (a, b) in gw.iter().zip(&ww) {
            match (a.parse::<f64>(), b.parse::<f64>()) {
                // one unit of the last printed digit
                (Ok(x), Ok(y)) => {
                    let decimals = b.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
                    let unit = 10f64.powi(-decimals);
                    assert!((x - y).abs() <= unit * 1.001, "{g}\nvs\n{w}");
                }
                _ => assert_eq!(a, b, "{g}\nvs\n{w}"),
            }
        }
    }
}

/// `docs/results.md` is what its JSON says: written again from `docs/results.json` and the bench
/// reports, without the models or the corpus it was measured with, it is the same bytes.
#[test]
fn the_results_report_is_written_again_from_its_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results.md");
    stdout(&[
        "results",
        "--from-json",
        "docs/results.json",
        "--bench",
        "docs/bench-1-thread.json",
        "docs/bench-2-threads.json",
        "-o",
        out.to_str().unwrap(),
    ]);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(root.join("docs/results.md")).unwrap()
    );
}
