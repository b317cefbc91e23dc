//! Reading recordings back: `info`, `recover` and `metrics`.

use anyhow::Context;
use std::path::{Path, PathBuf};

pub(super) fn recover(file: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    let done = ultrapose::record::recover::recover(file, out)?;
    let report = &done.report;
    let what = match (report.damage(), report.truncated) {
        (Some(d), _) => d,
        (None, true) => "the file was cut off; every complete chunk was kept".into(),
        (None, false) => "nothing was damaged".into(),
    };
    println!(
        "{}: {} frames recovered into {} ({what})",
        file.display(),
        done.frames,
        out.display()
    );
    Ok(())
}

pub(super) fn info(file: &std::path::Path) -> anyhow::Result<()> {
    // one streaming pass: the recording is never held in memory
    let (mut frames, mut first_time, mut last_time) = (0usize, None, 0.0);
    let (mut gt, mut pred, mut scores, mut invalid_imu, mut no_uwb) = (false, false, false, 0, 0);
    let mut origins = ultrapose::signals::frame::OriginCounts::default();
    let summary = ultrapose::record::stream_frames(file, |f| {
        origins.add(f.origins.as_ref());
        frames += 1;
        first_time.get_or_insert(f.sensor.time);
        last_time = f.sensor.time;
        gt |= f.ground_truth.is_some();
        pred |= f.prediction.is_some();
        scores |= f.score.is_some();
        invalid_imu += f.sensor.imu_valid.iter().any(|v| !v) as usize;
        no_uwb += (f.sensor.valid_pairs() == 0) as usize;
        Ok::<_, ultrapose::record::mcap_io::RecordError>(())
    })?;
    let report = &summary.report;
    if frames == 0 {
        anyhow::bail!("{}: holds no sensor frames", file.display());
    }
    println!("file        {} ({} bytes)", file.display(), report.bytes);
    if report.truncated {
        println!(
            "warning     the file ends without its footer (the writer was stopped early); every complete chunk was read"
        );
    }
    if summary.late_messages > 0 {
        println!(
            "warning     {} messages arrived more than {} frames out of order and were skipped",
            summary.late_messages,
            ultrapose::record::frame_stream::REORDER_FRAMES
        );
    }
    let fps = ultrapose::body::motion::MODEL_FPS;
    println!(
        "frames      {frames} ({:.2} s at {fps} fps)",
        last_time - first_time.unwrap_or(0.0) + 1.0 / fps as f64
    );
    println!(
        "content     sensors{}{}{}",
        if gt { ", ground truth" } else { "" },
        if pred { ", prediction" } else { "" },
        if scores { ", per-frame scores" } else { "" }
    );
    if let Some(p) = &summary.prediction_settings {
        println!(
            "prediction  model {}, {} driver, {} {} steps, λ {}, seed {}",
            p.model,
            p.driver,
            p.settings.sampler,
            p.settings.steps,
            p.settings.lambda,
            p.settings.seed
        );
    }
    println!("channels");
    for c in &report.channels {
        println!(
            "  {:<22} {:<34} {:>7} messages",
            c.topic, c.schema, c.messages
        );
    }
    println!("metadata");
    for (name, map) in &summary.metadata {
        for (k, v) in map {
            let v: String = v.chars().take(100).collect();
            println!("  {name}.{k} = {v}");
        }
    }
    println!(
        "gaps        {} marked; {} frames with a missing IMU, {} frames without UWB",
        summary.gaps.len(),
        invalid_imu,
        no_uwb
    );
    for g in summary.gaps.iter().take(20) {
        println!(
            "  frame {} (t = {:.3} s): {} frames, {}",
            g.frame, g.sensor_time, g.frames, g.what
        );
    }
    if let Some((imu, uwb)) = origins.lines() {
        println!("samples     IMU {imu}");
        println!("            UWB {uwb}");
    }
    if let Some(e) = summary.estimates.last() {
        use ultrapose::live::session::estimates::{heading_drift_line, pair_noise_line};
        println!(
            "estimates   {} while posing; at frame {}: {}",
            summary.estimates.len(),
            e.frame,
            pair_noise_line(&e.pair_noise_cm)
        );
        if let Some(deg) = &e.heading_drift_deg {
            println!("            {}", heading_drift_line(deg));
        }
    }
    if !summary.settings_changes.is_empty() {
        println!(
            "settings    changed {} times while posing",
            summary.settings_changes.len()
        );
    }
    for c in summary.settings_changes.iter().take(20) {
        println!(
            "  frame {} (t = {:.3} s): {}, {}",
            c.frame,
            c.sensor_time,
            c.model,
            c.settings.summary()
        );
    }
    Ok(())
}

pub(super) fn metrics(
    files: &[PathBuf],
    json: Option<&std::path::Path>,
    measured_only: bool,
) -> anyhow::Result<()> {
    let skel = ultrapose::body::Skeleton::smpl_male();
    let sites = ultrapose::body::SensorSites::from_offsets(skel);
    let (mut rows, mut ms, mut frames) = (Vec::new(), 0.0, 0usize);
    let (mut settings, mut measured, mut plausible) = (Vec::new(), Vec::new(), Vec::new());
    for file in files {
        let (rec, _) = ultrapose::record::read_recording(file)?;
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let pred = rec.prediction.as_ref().ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no prediction (run `ultrapose infer` first)",
                file.display()
            )
        })?;
        plausible.push(plausibility_row(&rec, pred, &name, skel));
        let Some(gt) = rec.ground_truth.as_ref() else {
            continue;
        };
        rows.push(ultrapose::eval::score_recording(&rec, &name).expect("posed, as said above"));
        if measured_only {
            let score = ultrapose::eval::metrics::measured_frames_score(
                &pred.motion,
                gt,
                &rec.frames,
                &rec.origins,
                skel,
                &sites,
            );
            measured.push((name.clone(), rec.frames.len(), score));
        }
        ms += pred.inference_ms.iter().map(|&m| m as f64).sum::<f64>();
        frames += pred.inference_ms.len();
        settings.push(serde_json::json!({"file": file.display().to_string(), "model": pred.model, "settings": pred.settings, "driver": pred.driver}));
    }
    let settings = match settings.len() {
        1 => settings.remove(0),
        _ => serde_json::Value::Array(settings),
    };
    let scored = !rows.is_empty();
    let mut report =
        ultrapose::eval::EvalReport::new(settings, rows, Some(ms / frames.max(1) as f64));
    report.plausibility = plausible;
    if scored {
        print!("{}{}", report.table(true), report.minute_lines());
    } else {
        println!("no ground truth to score against: what physics says of the motion");
    }
    print!(
        "{}",
        ultrapose::eval::plausibility::table(&report.plausibility)
    );
    for (name, frames, score) in measured {
        match score {
            Some((n, m)) => println!(
                "{name}: measured frames only ({n} of {frames}): JPE {:.2} cm, SIP {:.2}°, UWB violation {:.2} cm",
                m.jpe_cm, m.sip_deg, m.uwb_violation_cm
            ),
            None => {
                println!("{name}: does not say how its samples were made (not a live recording)")
            }
        }
    }
    if let Some(j) = json {
        std::fs::write(j, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", j.display()))?;
    }
    Ok(())
}

/// What physics says of a recording's prediction, and of its ground truth where it has one.
fn plausibility_row(
    rec: &ultrapose::record::Recording,
    pred: &ultrapose::record::Prediction,
    name: &str,
    skel: &ultrapose::body::Skeleton,
) -> ultrapose::eval::plausibility::PlausibilityRow {
    use ultrapose::eval::plausibility::{PlausibilityRow, plausibility};
    let ground_truth = rec.ground_truth.as_ref().map(|gt| {
        let poses: Vec<_> = (0..gt.len()).map(|f| gt.pose(skel, f)).collect();
        plausibility(
            gt,
            &ultrapose::poser::model::features::contact_labels(&poses),
            skel,
        )
    });
    PlausibilityRow {
        name: name.into(),
        prediction: plausibility(&pred.motion, &pred.contacts, skel),
        ground_truth,
    }
}

pub(super) fn uwb_noise(files: &[PathBuf], markdown: Option<&Path>) -> anyhow::Result<()> {
    use ultrapose::eval::uwb_noise;
    let logs = files
        .iter()
        .map(|f| ultrapose::record::sensor_files::dwm1001::read(f))
        .collect::<Result<Vec<_>, _>>()?;
    let real = uwb_noise::real_rows(&logs);
    let models = uwb_noise::model_rows(200_000, 0);
    let dirs: std::collections::BTreeSet<String> = files
        .iter()
        .filter_map(|f| f.parent().map(|p| format!("{}/*.csv", p.display())))
        .collect();
    let command = format!(
        "ultrapose uwb-noise {} --markdown FILE",
        dirs.into_iter().collect::<Vec<_>>().join(" ")
    );
    let text = uwb_noise::markdown(&real, &models, &command);
    print!("{text}");
    if let Some(p) = markdown {
        std::fs::write(p, &text).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    Ok(())
}
