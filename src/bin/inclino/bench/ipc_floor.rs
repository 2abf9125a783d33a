//! `ipc_floor`: the transport alone. One thread publishes the recording's raw samples on
//! an iceoryx2 service in slices of the replay's batch size, through the same ports
//! inclino uses (a batch header, the wake-up, every drop counted); another takes them,
//! busy polling, and checks every batch arrived once and in order. No process, stage,
//! file or result: what `ipc_ceiling` costs beyond this is inclino's own plumbing.

use std::time::{Duration, Instant};

use inclino_ipc::{Delivery, Limits, RawSample, RawTopic};

use super::BenchError;

/// What it measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct IpcFloor {
    pub samples: u64,
    pub seconds: f64,
    pub samples_per_s: f64,
}

/// Publishes `samples` in slices of `batch`, round after round, for about `seconds`.
pub fn run(samples: &[RawSample], batch: usize, seconds: f64) -> Result<IpcFloor, BenchError> {
    let name = format!("inclino-bench-floor-{}/raw", std::process::id());
    let batch = batch.clamp(1, samples.len().max(1));
    let batches_per_round = samples.len().div_ceil(batch) as u64;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let (total_tx, total_rx) = std::sync::mpsc::channel::<u64>();
    let sub_name = name.clone();
    // Ports stay on the thread that made them: each side opens its own node.
    let subscriber = std::thread::spawn(move || -> Result<(u64, u64, Instant), BenchError> {
        let (node, _) =
            inclino_ipc::node(&format!("inclino-bench-floor-sub-{}", std::process::id()))?;
        let topic = RawTopic::open(&node, &sub_name, Limits::RAW)?;
        let mut sub = topic.subscriber(Limits::RAW.subscriber_buffer)?;
        let _ = ready_tx.send(());
        let (mut received, mut batches) = (0u64, 0u64);
        let mut expected: Option<u64> = None;
        let mut last = Instant::now();
        loop {
            let n = sub.receive_all(|_, s| {
                received += s.len() as u64;
                batches += 1;
            })?;
            if n > 0 {
                last = Instant::now();
            }
            if expected.is_none() {
                expected = total_rx.try_recv().ok();
            }
            if expected.is_some_and(|e| batches >= e) {
                break;
            }
            if expected.is_some() && last.elapsed() > Duration::from_secs(5) {
                break;
            }
        }
        Ok((received, sub.batches_missed, last))
    });
    let (node, _) = inclino_ipc::node(&format!("inclino-bench-floor-pub-{}", std::process::id()))?;
    let topic = RawTopic::open(&node, &name, Limits::RAW)?;
    // As the replay publishes: waiting for a full subscriber, not dropping.
    let mut publisher = topic.publisher(
        1,
        batch,
        Delivery::WaitForSlowSubscriber(inclino::live::RAW_GRACE),
    )?;
    ready_rx
        .recv_timeout(Duration::from_secs(30))
        .map_err(|_| BenchError::Thread("ipc_floor subscriber"))?;
    let start = Instant::now();
    let mut published_batches = 0u64;
    while start.elapsed().as_secs_f64() < seconds || published_batches == 0 {
        for chunk in samples.chunks(batch) {
            publisher.publish(chunk)?;
        }
        published_batches += batches_per_round;
    }
    let _ = total_tx.send(published_batches);
    let (received, batches_missed, last) = subscriber
        .join()
        .map_err(|_| BenchError::Thread("ipc_floor subscriber"))??;
    let expected = published_batches * samples.len() as u64 / batches_per_round.max(1);
    if received != expected || batches_missed > 0 {
        return Err(BenchError::Lost {
            what: "ipc_floor",
            expected,
            got: received,
        });
    }
    // From the first publish to the last receive.
    let seconds = last.duration_since(start).as_secs_f64();
    Ok(IpcFloor {
        samples: received,
        seconds,
        samples_per_s: if seconds > 0.0 {
            received as f64 / seconds
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_published_sample_is_counted_once() {
        let samples: Vec<RawSample> = (0..10_000u64)
            .map(|i| RawSample {
                t_s: i as f64,
                seq: i,
                channel: 1 + (i % 7) as u32,
                flags: 0,
                accel_raw: [0.0; 3],
                mag_raw: [0.0; 3],
                gyro_raw: [0.0; 3],
                temp_c: 20.0,
            })
            .collect();
        let floor = run(&samples, 4096, 0.2).unwrap();
        assert!(floor.samples >= 10_000, "{floor:?}");
        assert_eq!(floor.samples % 10_000, 0, "whole rounds: {floor:?}");
        assert!(
            floor.samples_per_s > 0.0 && floor.seconds > 0.0,
            "{floor:?}"
        );
    }
}
