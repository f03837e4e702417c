//! Latency through a live pipe: `sgm-predict --checkpoint models/zara1` fed the sample stream
//! one frame at a time, each frame's rows followed by its end marker (a blank line), the next
//! frame written only once the answer is read. Per frame it times the end marker's write to
//! the answer's arrival, and prints p50 / p99 beside the model's own per-frame latency
//! (update + forecast, from sgm-predict's summary on stderr), so the difference is what the
//! pipe, the parsing and the output cost.
//!
//! `cargo bench -p sgm-predict --bench pipe_latency [-- --passes N]` (default 3 passes over the
//! 39 frames of `examples/streaming/zara1_tracks.csv`).

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Instant;

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let rank = ((q / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

/// The `pXX` value of sgm-predict's summary line.
fn summary_value(stderr: &str, key: &str) -> Option<f64> {
    let line = stderr
        .lines()
        .rev()
        .find(|l| l.contains("per-frame latency"))?;
    let mut words = line.split_whitespace();
    words.find(|w| *w == key)?;
    words.next()?.parse().ok()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let passes: usize = args
        .iter()
        .position(|a| a == "--passes")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sample = std::fs::read_to_string(root.join("examples/streaming/zara1_tracks.csv"))
        .expect("the sample stream");
    let mut frames: Vec<(f64, Vec<String>)> = Vec::new();
    for line in sample.lines().skip(1) {
        let t: f64 = line.split(',').next().unwrap().parse().unwrap();
        match frames.last_mut() {
            Some((time, rows)) if *time == t => rows.push(line.to_string()),
            _ => frames.push((t, vec![line.to_string()])),
        }
    }
    println!(
        "| pass | frames | pipe p50 ms | pipe p99 ms | model p50 ms | model p99 ms | pipe − model, p50 / p99 ms |"
    );
    println!("|---|---|---|---|---|---|---|");
    for pass in 1..=passes {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sgm-predict"))
            .current_dir(&root)
            .args(["--checkpoint", "models/zara1", "--top", "3"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("sgm-predict runs");
        let mut stdin = child.stdin.take().unwrap();
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        writeln!(stdin, "time,id,x,y").unwrap();
        let mut pipe = Vec::new();
        let mut answer = String::new();
        for (_, rows) in &frames {
            for r in rows {
                writeln!(stdin, "{r}").unwrap();
            }
            stdin.flush().unwrap();
            let start = Instant::now();
            stdin.write_all(b"\n").unwrap();
            stdin.flush().unwrap();
            answer.clear();
            stdout.read_line(&mut answer).expect("an answer");
            pipe.push(start.elapsed().as_secs_f64() * 1e3);
        }
        drop(stdin);
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let (m50, m99) = (
            summary_value(&stderr, "p50").unwrap_or(f64::NAN),
            summary_value(&stderr, "p99").unwrap_or(f64::NAN),
        );
        let (p50, p99) = (percentile(&mut pipe, 50.0), percentile(&mut pipe, 99.0));
        println!(
            "| {pass} | {} | {p50:.2} | {p99:.2} | {m50:.2} | {m99:.2} | {:.2} / {:.2} |",
            pipe.len(),
            p50 - m50,
            p99 - m99
        );
    }
}
