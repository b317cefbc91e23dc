//! `ultrapose train`: a new model, a resumed one, or a fine-tune on recordings.

use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct TrainArgs {
    /// Size preset for a new model.
    #[arg(long, value_parser = super::named::<ultrapose::poser::model::config::Preset>(), default_value = "compact")]
    pub(super) config: ultrapose::poser::model::config::Preset,
    /// Training corpus (from `ultrapose corpus build`).
    #[arg(long, required_unless_present = "recordings")]
    pub(super) corpus: Option<PathBuf>,
    /// Fine-tune on recordings with measured sensors and ground truth (e.g. from
    /// `import-dataset`) instead of a corpus; needs --resume. Uses the paper's settings for real
    /// data: `uip` noise on the measured signals, weight decay 4e-5 (λ stays the base model's).
    #[arg(long, num_args = 1.., conflicts_with = "corpus", requires = "resume")]
    pub(super) recordings: Vec<PathBuf>,
    /// Recordings for the validation loss when fine-tuning.
    #[arg(long, num_args = 1..)]
    pub(super) validation_recordings: Vec<PathBuf>,
    /// Validation corpus: validation loss every epoch.
    #[arg(long)]
    pub(super) validation: Option<PathBuf>,
    /// Model directory to write (checkpointed every epoch).
    #[arg(short, long)]
    pub(super) out: PathBuf,
    /// Continue from this model directory (its weights; its optimizer state too when it is --out).
    #[arg(long)]
    pub(super) resume: Option<PathBuf>,
    #[arg(long)]
    pub(super) epochs: Option<usize>,
    #[arg(long)]
    pub(super) batch: Option<usize>,
    #[arg(long)]
    pub(super) lr: Option<f64>,
    #[arg(long)]
    pub(super) steps_per_epoch: Option<usize>,
    /// Train an ablation of the paper's model: without the layouts (no-spl), without the
    /// Rotation Estimator, or without UWB at all (imu-only). With --resume from another model:
    /// that model's denoiser carried into the ablation (its Rotation Estimator dropped), so an
    /// IMU-only model starts from what the full one learned of the IMUs.
    #[arg(long, value_parser = super::named::<ultrapose::poser::model::config::Ablation>())]
    pub(super) ablation: Option<ultrapose::poser::model::config::Ablation>,
    /// `regression`: the same network trained as a deterministic regressor (x_t always zero),
    /// the baseline that says whether the diffusion objective or the budget limits the model.
    #[arg(long, value_parser = super::named::<ultrapose::poser::model::config::Objective>(), default_value = "diffusion")]
    pub(super) objective: ultrapose::poser::model::config::Objective,
    /// The frame of the joint rotations the network predicts: local (SMPL's, the reference's)
    /// or root-relative (TransPose's: a sensor's bone is its measured orientation).
    #[arg(long, value_parser = super::named::<ultrapose::poser::model::config::JointRotations>(), default_value = "local")]
    pub(super) joint_rotations: ultrapose::poser::model::config::JointRotations,
    /// With root-relative rotations: the sensors' bones are predicted as corrections to their
    /// measured orientations (a skip connection around the denoiser).
    #[arg(long)]
    pub(super) sensor_skip: bool,
    /// The canonical layouts enter the Rotation Estimator turned into the root's frame by the
    /// body's fit (a new model, or a resumed one from here on).
    #[arg(long)]
    pub(super) body_fit_layout: bool,
    /// With the sensor skip: the thighs and upper arms are predicted as corrections to the
    /// rotations the body's fit of the layout implies (a new model, or a resumed one from here
    /// on).
    #[arg(long)]
    pub(super) limb_fit_skip: bool,
    /// Weight of the joint-position loss (the mean distance in metres of the predicted joints
    /// from the true ones, in the root's frame; 0: the paper's losses only).
    #[arg(long)]
    pub(super) position_weight: Option<f64>,
    /// Weight of the Rotation Estimator's layout loss (the mean distance in metres of its
    /// oriented layout from the true sensor positions, in the root's frame; 0: it learns through
    /// the denoiser only, as in the paper).
    #[arg(long)]
    pub(super) layout_weight: Option<f64>,
    /// Share of training windows synthesized without sensor errors (default 0.6).
    #[arg(long, value_parser = share)]
    pub(super) clean_share: Option<f64>,
    /// Share of the noisy windows given the errors of real sensors (`real`'s strap
    /// misalignment, heading drift, pair biases, IMU noise and body shadowing) instead of `uip`
    /// (default 0).
    #[arg(long, value_parser = share)]
    pub(super) real_share: Option<f64>,
    #[arg(long)]
    pub(super) seed: Option<u64>,
}

pub(super) fn train(args: TrainArgs) -> anyhow::Result<()> {
    use ultrapose::motion_io::corpus::Corpus;
    use ultrapose::poser::model::LoadedModel;
    use ultrapose::poser::train::{TrainSettings, WindowSource, prepare_run_dir, train};
    if !args.recordings.is_empty() {
        return fine_tune(args);
    }
    let corpus_path = args.corpus.clone().expect("clap requires --corpus");
    let corpus = Corpus::load(&corpus_path)?;
    let validation = match &args.validation {
        Some(p) => Some(Corpus::load(p)?),
        None => None,
    };
    let mut settings = TrainSettings::default();
    apply_train_args(&args, &mut settings);
    if args.resume.as_ref().is_some_and(|r| *r != args.out) {
        // a new run from trained weights needs no warm-up before the velocity loss
        settings.velocity_loss_from_epoch = 0;
    }
    let name = args
        .out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "model".into());
    let mut model = match &args.resume {
        Some(dir) => match args.ablation {
            Some(a) if *dir != args.out => LoadedModel::load_as(dir, a)?,
            _ => LoadedModel::load(dir)?,
        },
        None => {
            let mut cfg = ultrapose::poser::model::config::PoserConfig::preset(args.config)
                .with_ablation(args.ablation.unwrap_or_default());
            cfg.objective = args.objective;
            cfg.joint_rotations = args.joint_rotations;
            cfg.sensor_skip = args.sensor_skip;
            cfg.limb_fit_skip = args.limb_fit_skip;
            let mut sampling = ultrapose::settings::SampleSettings::default();
            if cfg.regression_step().is_some() {
                // every step of a chain would give the regressor's same answer
                sampling.steps = 1;
            }
            LoadedModel::init(&name, cfg, sampling)?
        }
    };
    // the body-fit settings apply to a new model or to a resumed one from here on; a resumed
    // model's thigh and upper-arm rows then become corrections: its 6D rows and the fit's add up
    // to about twice one rotation, which decodes as that rotation, so it starts near where it was
    anyhow::ensure!(
        !args.limb_fit_skip || model.info.config.sensor_skip,
        "--limb-fit-skip: the model has no sensor skip, which the limbs' rows are part of"
    );
    model.info.config.body_fit_layout |= args.body_fit_layout;
    model.info.config.limb_fit_skip |= args.limb_fit_skip;
    model.net.config = model.info.config.clone();
    prepare_run_dir(&args.out, args.resume.as_deref())?;
    model.info.name = name;
    model
        .info
        .training
        .record_corpus(&corpus_path, &corpus, &settings)?;
    println!(
        "training {} ({} preset, {} parameters) on {} clips ({:.1} min) for {} epochs",
        model.info.name,
        model.info.config.preset,
        ultrapose::poser::model::networks::parameter_count(&model.info.config)?,
        corpus.info.clips.len(),
        corpus.minutes(),
        settings.epochs
    );
    let val_motions = validation
        .as_ref()
        .map(|v| v.motions.clone())
        .unwrap_or_default();
    let frames: Vec<usize> = corpus.motions.iter().map(|m| m.len()).collect();
    let weights = ultrapose::poser::train::dataset_weights(&corpus.dataset_groups(), &frames);
    // each epoch: the checkpoint samples a spread of validation clips, as `ultrapose eval` would
    let clips = ultrapose::eval::run::checkpoint_clips(&val_motions);
    let on_epoch = |dir: &std::path::Path,
                    _: &ultrapose::poser::train::EpochLog|
     -> ultrapose::poser::train::EpochScores {
        if clips.is_empty() {
            return Ok(None);
        }
        let (r, alone) = ultrapose::eval::run::score_checkpoint(dir, &clips)?;
        let alone = alone.mean;
        println!(
            "          validation sample: JPE {:.2} cm, SIP {:.2}°, UWB violation {:.2} cm; network alone JPE {:.2} cm, SIP {:.2}°",
            r.mean.jpe_cm,
            r.mean.sip_deg,
            r.mean.uwb_violation_mean_cm.unwrap_or(0.0),
            alone.jpe_cm,
            alone.sip_deg
        );
        // the learning curve of the network on its own, beside the guided one
        let mut scores = serde_json::to_value(&r.mean)?;
        scores["network_alone"] = serde_json::to_value(&alone)?;
        Ok(Some(scores))
    };
    let source = WindowSource::new(&corpus.motions, Some(&weights), &model, &settings)?;
    let val_source = (!val_motions.is_empty())
        .then(|| WindowSource::new(&val_motions, None, &model, &settings).ok())
        .flatten();
    let state = train(
        &mut model, source, val_source, &settings, &args.out, on_epoch,
    )?;
    print_done(&args.out, &state);
    Ok(())
}

/// A share of windows: a number from 0 to 1.
fn share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("'{s}' is not a share from 0 to 1")),
    }
}

/// Training settings from the command line over `settings`.
pub(super) fn apply_train_args(
    args: &TrainArgs,
    settings: &mut ultrapose::poser::train::TrainSettings,
) {
    if let Some(e) = args.epochs {
        settings.epochs = e;
        // keep the decay points at the same share of the run
        settings.lr_decay_epochs = vec![e * 6 / 10, e * 87 / 100];
    }
    if let Some(b) = args.batch {
        settings.batch = b;
    }
    if let Some(lr) = args.lr {
        settings.learning_rate = lr;
    }
    if let Some(s) = args.steps_per_epoch {
        settings.steps_per_epoch = s;
    }
    if let Some(s) = args.seed {
        settings.seed = s;
    }
    if let Some(w) = args.position_weight {
        settings.position_weight = w;
    }
    if let Some(w) = args.layout_weight {
        settings.layout_weight = w;
    }
    if let Some(c) = args.clean_share {
        settings.clean_fraction = c;
    }
    if let Some(r) = args.real_share {
        settings.real_sensor_fraction = r;
    }
}

/// Fine-tuning a trained model on recordings with measured sensors (the paper's step for UIP-DB
/// and GIP-DB): a new model directory whose record names the recordings it learned from.
pub(super) fn fine_tune(args: TrainArgs) -> anyhow::Result<()> {
    use ultrapose::poser::train::{TrainSettings, WindowSource, prepare_run_dir, train};
    let train_recs = ultrapose::record::read_training_pairs(&args.recordings)?;
    let val_recs = ultrapose::record::read_training_pairs(&args.validation_recordings)?;
    let resume = args.resume.clone().expect("clap requires --resume");
    let mut model = ultrapose::poser::model::LoadedModel::load(&resume)?;
    let mut settings = TrainSettings {
        // the paper's noisy real-data configuration
        weight_decay: 4e-5,
        epochs: 10,
        ..Default::default()
    };
    apply_train_args(&args, &mut settings);
    prepare_run_dir(&args.out, Some(&resume))?;
    let source = WindowSource::from_recordings(&train_recs, &model, &settings)?;
    let val_source = (!val_recs.is_empty())
        .then(|| WindowSource::from_recordings(&val_recs, &model, &settings))
        .transpose()?;
    model.info.name = args
        .out
        .file_name()
        .map_or("fine-tuned".into(), |n| n.to_string_lossy().to_string());
    // λ stays the base model's: the paper's 50 for noisy data is on the reference's scale; on
    // ours the `uip` sweep in docs/results.md is best near 5 and diverges at 50
    let frames: usize = train_recs.iter().map(|(m, _)| m.len()).sum();
    let rec = &mut model.info.training;
    rec.record_recordings(&resume, &args.recordings, frames)?;
    println!(
        "fine-tuning {} on {} recordings ({:.1} min) for {} epochs",
        resume.display(),
        args.recordings.len(),
        rec.corpus_minutes,
        settings.epochs
    );
    let state = train(
        &mut model,
        source,
        val_source,
        &settings,
        &args.out,
        |_, _| Ok(None),
    )?;
    print_done(&args.out, &state);
    Ok(())
}

fn print_done(out: &std::path::Path, state: &ultrapose::poser::train::TrainState) {
    println!(
        "{}: {} epochs, {} steps, {:.0} s",
        out.display(),
        state.epoch,
        state.step,
        state.seconds
    );
}
