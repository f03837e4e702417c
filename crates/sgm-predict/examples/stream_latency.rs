//! The streaming path's latency: a `Predictor` fed a 10 Hz stream of N walkers,
//! timed per frame (update with its history bookkeeping + forecast; the bookkeeping, update and
//! the resampled history, also alone, though forecast() builds the history once more), for the cpu and sgm
//! presets at the ETH/UCY sizes (T_obs 8, T' 12, dt 0.4 s, K 20; untrained weights: the time
//! does not depend on them). Prints a markdown table.
//!
//! `cargo run --release -p sgm-predict --example stream_latency [-- FRAMES]` (default 100 timed
//! frames, 20 for the sgm preset at 200 people).

use burn::prelude::*;
use sgm_model::{Observation, Predictor, PredictorSettings, SgmConfig};
use sgm_predict::LatencyLog;

fn main() -> anyhow::Result<()> {
    let frames: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(100);
    #[allow(deprecated)] // the CI backend
    let device = Device::ndarray();
    println!(
        "| preset | people | frames timed | median ms | p99 ms | max ms | of which bookkeeping, median ms |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, base) in [("cpu", SgmConfig::cpu()), ("sgm", SgmConfig::new())] {
        let config = base.with_t_obs(8).with_t_pred(12).with_dt(0.4);
        for n in [10usize, 50, 200] {
            let timed = if name == "sgm" && n == 200 {
                frames.min(20)
            } else {
                frames
            };
            let mut predictor = Predictor::new(
                config.init(&device),
                &config,
                &device,
                PredictorSettings {
                    robot: Some(0),
                    ..PredictorSettings::default()
                },
            );
            // Walkers on a grid, each at its own constant velocity; 10 Hz frames.
            let walker = |i: usize, t: f64| {
                let (row, col) = ((i / 20) as f64, (i % 20) as f64);
                let (vx, vy) = ((i % 7) as f64 * 0.2 - 0.6, (i % 5) as f64 * 0.2 - 0.4);
                Observation {
                    id: i as i64,
                    x: col * 1.5 + vx * t,
                    y: row * 1.5 + vy * t,
                }
            };
            // 8 frames of warm-up (history fills, first forwards), then the timed ones.
            let (mut times, mut books) = (LatencyLog::default(), LatencyLog::default());
            for k in 0..8 + timed {
                let t = 0.1 * k as f64;
                let frame: Vec<Observation> = (0..n).map(|i| walker(i, t)).collect();
                let start = std::time::Instant::now();
                predictor.update(t, &frame)?;
                // The history on the model's grid: what forecast() builds before the model.
                let history = predictor.history();
                let book = start.elapsed().as_secs_f64() * 1e3;
                anyhow::ensure!(k == 0 || history.len() == n);
                let out = predictor.forecast().map_err(|e| anyhow::anyhow!("{e:?}"))?;
                let ms = start.elapsed().as_secs_f64() * 1e3;
                anyhow::ensure!(k == 0 || out.len() == n, "everyone forecast");
                if k >= 8 {
                    times.record(ms);
                    books.record(book);
                }
            }
            // The nearest-rank percentiles sgm-predict prints.
            let frames_timed = times.len();
            let p = |s: &LatencyLog, q| s.percentile(q).expect("frames were timed");
            println!(
                "| {name} | {n} | {frames_timed} | {:.1} | {:.1} | {:.1} | {:.2} |",
                p(&times, 50.0),
                p(&times, 99.0),
                p(&times, 100.0),
                p(&books, 50.0)
            );
        }
    }
    Ok(())
}
