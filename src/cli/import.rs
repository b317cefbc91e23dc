//! Bringing data in: `import`, `import-sensors`, `synth`, `import-dataset` and `corpus build`.

use anyhow::Context;
use std::path::PathBuf;
use ultrapose::motion_io::{self, ImportOptions};
use ultrapose::settings::Named;

#[derive(clap::Args)]
pub(super) struct ImportArgs {
    pub(super) file: PathBuf,
    /// Skeleton for an AMC file (default: <subject>.asf next to it or one folder up).
    #[arg(long)]
    pub(super) asf: Option<PathBuf>,
    /// Frame rate to use instead of the file's.
    #[arg(long)]
    pub(super) fps: Option<f32>,
}

#[derive(clap::Args)]
pub(super) struct SynthArgs {
    pub(super) file: PathBuf,
    /// Noise model: clean, uip, nlos, dropout, or a '+' combination.
    #[arg(long, default_value = "clean")]
    pub(super) noise: String,
    #[arg(long, default_value_t = 0)]
    pub(super) seed: u64,
    #[arg(short, long)]
    pub(super) out: PathBuf,
    #[arg(long)]
    pub(super) asf: Option<PathBuf>,
    #[arg(long)]
    pub(super) fps: Option<f32>,
    /// Keep only this many seconds from the start.
    #[arg(long)]
    pub(super) seconds: Option<f32>,
    /// Repeat the motion (each repeat continuing where the last one ended) to this length,
    /// for long test recordings.
    #[arg(long)]
    pub(super) loop_to_seconds: Option<f32>,
}

#[derive(clap::Args)]
pub(super) struct ImportSensorsArgs {
    /// One file per sensor, recorded together.
    #[arg(required = true)]
    pub(super) files: Vec<PathBuf>,
    /// KEY=SITE: the files whose name holds KEY (a serial, a segment name) are sensor SITE (lw,
    /// rw, lk, rk, head, root, or skip). Without it a file named for a body segment (Pelvis,
    /// LTibia, RShank, Head, LWrist, …) goes to that segment's site.
    #[arg(long, value_parser = ultrapose::record::sensor_files::parse_map_entry)]
    pub(super) map: Vec<(String, Option<usize>)>,
    /// Calibrate on a still pose at the start (sensor-to-bone alignment and heading reset).
    #[arg(long, value_parser = super::named::<ultrapose::live::calibration::CalibrationPose>())]
    pub(super) calibrate: Option<ultrapose::live::calibration::CalibrationPose>,
    /// The still span to calibrate on, seconds from the start: FROM..TO.
    #[arg(long, default_value = "0..1", value_parser = parse_span)]
    pub(super) still: (f64, f64),
    #[arg(short, long)]
    pub(super) out: PathBuf,
}

fn parse_span(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("'{s}' is not FROM..TO in seconds (e.g. 0..1)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b): (f64, f64) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
    (a < b).then_some((a, b)).ok_or_else(bad)
}

pub(super) fn import_sensors(args: ImportSensorsArgs) -> anyhow::Result<()> {
    use ultrapose::body::sensors::SENSOR_NAMES;
    use ultrapose::record::sensor_files as files;
    let tracks = args
        .files
        .iter()
        .map(|f| files::read_track(f))
        .collect::<Result<Vec<_>, _>>()?;
    let (sites, notes) = files::assign_sites(&tracks, &args.map)?;
    for n in &notes {
        println!("{n}");
    }
    let calibrate = args
        .calibrate
        .map(|pose| ultrapose::live::file_import::CalibrateOn {
            pose,
            still: args.still,
        });
    let done = ultrapose::live::file_import::assemble(&tracks, &sites, calibrate)?;
    let rec = &done.recording;
    for ((t, s), invalid) in tracks.iter().zip(&sites).zip(&done.invalid_samples) {
        if let Some(s) = s {
            println!(
                "{:<5} {} ({}, {} Hz, {} samples{})",
                SENSOR_NAMES[*s],
                t.name(),
                t.format,
                t.rate_hz,
                t.samples.len(),
                match invalid {
                    0 => String::new(),
                    n => format!(
                        "; {n} not a rotation or an acceleration a worn IMU measures, taken as missing"
                    ),
                }
            );
        }
    }
    println!(
        "missing sites: {}",
        rec.meta("capture", "missing_sites").unwrap_or("none")
    );
    if let Some(c) = &done.calibration {
        println!(
            "calibration residual (acceleration spread, orientation wobble): {}",
            c.residual_line()
        );
    }
    let mut counts = ultrapose::signals::frame::OriginCounts::default();
    rec.origins.iter().for_each(|o| counts.add(Some(o)));
    if let Some((imu, _)) = counts.lines() {
        println!("IMU samples: {imu}");
    }
    ultrapose::record::write_recording(&args.out, rec)?;
    println!(
        "{}: {} frames, {:.2} s, {} gap marks",
        args.out.display(),
        rec.frames.len(),
        rec.duration_s(),
        rec.gaps.len()
    );
    Ok(())
}

#[derive(clap::Subcommand)]
pub(super) enum CorpusCommand {
    /// Import every clip of a manifest split into one corpus file.
    Build {
        #[arg(long, default_value = "../shared/motion/manifest.csv")]
        manifest: PathBuf,
        #[arg(long, default_value = "train")]
        split: String,
        #[arg(short, long)]
        out: PathBuf,
    },
}

pub(super) fn import(args: ImportArgs) -> anyhow::Result<()> {
    let ImportArgs { file, asf, fps } = args;
    let clip = motion_io::import(&file, &ImportOptions { fps, asf })?;
    println!("file        {}", file.display());
    println!(
        "format      {} ({} joints, rig: {})",
        clip.format, clip.source_joints, clip.rig
    );
    println!(
        "source      {} frames at {:.2} fps ({:.2} s)",
        clip.source_frames,
        clip.source_fps,
        clip.source_frames as f32 / clip.source_fps
    );
    println!(
        "imported    {} frames at {} fps ({:.2} s)",
        clip.motion.len(),
        clip.motion.fps,
        clip.motion.duration_s()
    );
    match &clip.quality {
        Some(q) => println!(
            "retarget    mean bone-direction error {:.1}° (worst {} {:.1}°; clips above {:.0}° are rejected from corpora)",
            q.mean_deg,
            q.worst_bone,
            q.worst_deg,
            motion_io::corpus::MAX_RETARGET_ERROR_DEG
        ),
        None => println!("retarget    none needed (SMPL motion)"),
    }
    Ok(())
}

pub(super) fn synth(args: SynthArgs) -> anyhow::Result<()> {
    let SynthArgs {
        file,
        noise,
        seed,
        out,
        asf,
        fps,
        seconds,
        loop_to_seconds,
    } = args;
    let noise: ultrapose::signals::NoiseModel = noise.parse().map_err(anyhow::Error::msg)?;
    let clip = motion_io::import(&file, &ImportOptions { fps, asf })?;
    let mut motion = clip.motion;
    if let Some(s) = seconds {
        let n = ((s * motion.fps) as usize).clamp(1, motion.len());
        motion = motion.slice(0..n);
    }
    if let Some(total) = loop_to_seconds {
        motion = motion.looped((total * motion.fps) as usize);
    }
    let rec = ultrapose::record::Recording::synthesized(
        &motion,
        &noise,
        seed,
        &[
            ("source_file", file.display().to_string()),
            ("source_format", clip.format.into()),
            ("rig", clip.rig.clone()),
        ],
    );
    ultrapose::record::write_recording(&out, &rec)?;
    println!(
        "{}: {} frames ({:.2} s), noise {noise}, seed {seed}",
        out.display(),
        rec.frames.len(),
        rec.duration_s()
    );
    Ok(())
}

pub(super) fn corpus_build(
    manifest: &std::path::Path,
    split: &str,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} clips ({eta})")
            .unwrap(),
    );
    bar.set_message(format!("importing {split}"));
    let corpus = motion_io::corpus::build(&manifest, &split, &bar)?;
    bar.finish_and_clear();
    corpus
        .save(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: {} clips, {:.1} min at 60 fps, {} rejected",
        out.display(),
        corpus.info.clips.len(),
        corpus.minutes(),
        corpus.info.rejects.len()
    );
    for (lic, mins) in corpus.licences() {
        println!("  {mins:7.1} min  {lic}");
    }
    for r in &corpus.info.rejects {
        println!("  rejected {}: {}", r.file, r.reason);
    }
    Ok(())
}

/// A research dataset's takes as recordings: `out` is the recording, or for a processed split
/// (many takes) the folder that receives `<take>.mcap` for each.
pub(super) fn import_dataset(
    file: &std::path::Path,
    opts: &ultrapose::record::research::ResearchOptions,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let takes = ultrapose::record::research::import_research(file, opts)?;
    let split = opts.format == ultrapose::record::research::ResearchFormat::ProcessedPt;
    if split {
        std::fs::create_dir_all(out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
    }
    for take in &takes {
        let path = if split {
            out.join(format!("{}.mcap", take.name))
        } else {
            out.to_owned()
        };
        write_take(&path, take, file)?;
    }
    Ok(())
}

/// Imports every file of a dataset's split into `out`. A file that cannot be imported is named
/// and skipped; the others are written, and the command then fails saying how many were skipped.
pub(super) fn import_dataset_split(
    root: &std::path::Path,
    opts: &ultrapose::record::research::ResearchOptions,
    split: ultrapose::record::research_splits::Split,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use ultrapose::record::research_splits::{split_files, take_name};
    let files = split_files(opts.format, root, split).map_err(|e| anyhow::anyhow!(e))?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let (mut takes, mut skipped) = (0, 0);
    for file in &files {
        match ultrapose::record::research::import_research(file, opts) {
            Ok(imported) => {
                for mut take in imported {
                    let name = take_name(root, file, &take.name);
                    take.recording.set_meta("provenance", "split", split.word());
                    write_take(&out.join(format!("{name}.mcap")), &take, file)?;
                    takes += 1;
                }
            }
            Err(e) => {
                eprintln!("skipped: {e}");
                skipped += 1;
            }
        }
    }
    println!(
        "{} split of {}: {takes} takes from {} files into {}",
        split.word(),
        root.display(),
        files.len() - skipped,
        out.display()
    );
    if skipped > 0 {
        anyhow::bail!(
            "{skipped} of {} files of the {} split could not be imported (named above); the others were",
            files.len(),
            split.word()
        );
    }
    Ok(())
}

/// Writes one imported take and prints what its checks found.
pub(super) fn write_take(
    path: &std::path::Path,
    take: &ultrapose::record::research::ResearchImport,
    source: &std::path::Path,
) -> anyhow::Result<()> {
    let r = &take.report;
    ultrapose::record::write_recording(path, &take.recording)?;
    println!(
        "{}: {} frames ({:.1} s) from {}",
        path.display(),
        r.frames,
        r.frames as f32 / ultrapose::body::motion::MODEL_FPS,
        source.display()
    );
    println!(
        "  sensors   stored {:?} as lw, rw, lk, rk, head, root; rotation speed follows the bones with correlation {}",
        r.sensor_order,
        r.order_correlation.map(|c| format!("{c:.2}")).join(" ")
    );
    println!(
        "  checks    accelerations {:.2}× what the ground truth implies; {} missing IMU values filled, {} sensor frames left invalid, {} frames trimmed",
        r.acc_ratio, r.filled_values, r.invalid_sensor_frames, r.trimmed_frames
    );
    Ok(())
}
