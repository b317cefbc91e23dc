#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;
use ultrapose::poser::model::LoadedModel;
use ultrapose::poser::train::{Adam, TrainSettings, WindowSource, batch_loss};
#[test]
#[ignore]
fn train_step_timing() {
    use rand::SeedableRng;
    let (rec, _) = ultrapose::record::read_recording(std::path::Path::new("recordings/demo.mcap")).unwrap();
    let gt = rec.ground_truth.clone().unwrap();
    let cfg = ultrapose::poser::PoserConfig::preset("compact").unwrap();
    let ts = TrainSettings::default();
    let m = LoadedModel::init("bench", cfg.clone(), Default::default()).unwrap();
    let src = WindowSource::new(std::slice::from_ref(&gt), None, &m, &ts).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let sched = ultrapose::poser::schedule::Schedule::sqrt(cfg.diffusion_steps);
    let mut adam = Adam::new(&m, 1e-4, 0.0).unwrap();
    let batch = src.batch(ts.batch, &mut rng, true);
    if std::env::var("KEEP").is_ok() { ultrapose::allocator::keep_freed_pages(); }
    let steps: usize = std::env::var("STEPS").map(|s| s.parse().unwrap()).unwrap_or(4);
    for i in 0..steps {
        let t = std::time::Instant::now();
        let (loss, _) = batch_loss(&m, &sched, &batch, true, true).unwrap();
        let t1 = t.elapsed().as_secs_f64();
        let g = loss.backward().unwrap();
        let t2 = t.elapsed().as_secs_f64();
        adam.update(&g, 5.0).unwrap();
        let t3 = t.elapsed().as_secs_f64();
        eprintln!("step {i}: fwd {t1:.3} bwd {:.3} adam {:.3} total {t3:.3}", t2 - t1, t3 - t2);
    }
}
