//! The comparison a monitoring engineer would otherwise build: the same stages behind a
//! JSON-over-Unix-socket transport, one JSON object a sample a line (the shape of the
//! MQTT/JSON stacks many monitoring systems use). A producer thread writes raw samples,
//! a server thread parses them, runs the same `Pipeline` in batches and writes every
//! result as JSON, and a consumer thread parses the results. serde_json on every side.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::Instant;

use inclino_ipc::RawSample;
use inclino_sdk::{Batch, InputColumns};
use serde::{Deserialize, Serialize};

use super::BenchError;
use inclino::pipeline::BATCH_SAMPLES;
use inclino::{Pipeline, Registry, Site};

#[derive(Serialize, Deserialize)]
struct RawJson {
    channel: u32,
    seq: u64,
    t_s: f64,
    temp_c: f64,
    a1: f64,
    a2: f64,
    a3: f64,
    m1: f64,
    m2: f64,
    m3: f64,
}

/// What a results message carries: the results CSV's columns (`null` for an empty cell).
#[derive(Serialize, Deserialize)]
struct ResultJson {
    channel: u32,
    seq: u64,
    t_s: f64,
    zenith_deg: Option<f64>,
    azimuth_deg: Option<f64>,
    sighting_deg: Option<f64>,
    heading_deg: Option<f64>,
    tilt1_deg: Option<f64>,
    tilt2_deg: Option<f64>,
    gravity: Option<f64>,
    field_nt: Option<f64>,
    dip_deg: Option<f64>,
    flags: u32,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// What it measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct JsonSocket {
    pub samples: u64,
    pub seconds: f64,
    pub samples_per_s: f64,
}

/// Sends `total` samples (the recording over and over, seq advancing) through the JSON
/// stack; channel ids must be 1..=the site's channel count, in slot order.
pub fn run(
    site: &Site,
    recording: &[RawSample],
    total: u64,
    dir: &Path,
) -> Result<JsonSocket, BenchError> {
    let io = |what: &str, e: std::io::Error| BenchError::Io {
        path: dir.join(what),
        reason: e.to_string(),
    };
    let in_path = dir.join("json-in.sock");
    let out_path = dir.join("json-out.sock");
    let in_listener = UnixListener::bind(&in_path).map_err(|e| io("json-in.sock", e))?;
    let out_listener = UnixListener::bind(&out_path).map_err(|e| io("json-out.sock", e))?;
    let inputs = InputColumns {
        magnetometer: true,
        gyro: true,
        temperature: true,
    };
    let mut pipeline =
        Pipeline::build(site, inputs, &Registry::builtin()).map_err(|e| BenchError::Stages {
            path: site.path.clone(),
            reason: e.to_string(),
        })?;
    let channels = site.context.channels.len() as u32;
    // Passes continue time and sequence numbers, as `inclino replay --loop` does.
    let plan = crate::commands::replay::Plan::new(recording, None);

    std::thread::scope(|scope| {
        let producer = scope.spawn(|| -> std::io::Result<()> {
            let mut w = BufWriter::with_capacity(1 << 16, UnixStream::connect(&in_path)?);
            let mut sent = 0u64;
            let mut failed = None;
            'passes: for pass in 0.. {
                for i in 0..recording.len() {
                    if sent == total {
                        break 'passes;
                    }
                    plan.expand(recording, i, pass, |s| {
                        let m = RawJson {
                            channel: s.channel,
                            seq: s.seq,
                            t_s: s.t_s,
                            temp_c: s.temp_c,
                            a1: s.accel_raw[0],
                            a2: s.accel_raw[1],
                            a3: s.accel_raw[2],
                            m1: s.mag_raw[0],
                            m2: s.mag_raw[1],
                            m3: s.mag_raw[2],
                        };
                        if let Err(e) = serde_json::to_writer(&mut w, &m)
                            .map_err(std::io::Error::from)
                            .and_then(|_| w.write_all(b"\n"))
                        {
                            failed.get_or_insert(e);
                        }
                    });
                    if let Some(e) = failed.take() {
                        return Err(e);
                    }
                    sent += 1;
                }
            }
            w.flush()
        });
        let consumer = scope.spawn(|| -> std::io::Result<JsonSocket> {
            let r = BufReader::with_capacity(1 << 16, UnixStream::connect(&out_path)?);
            let mut n = 0u64;
            let mut first = None;
            let mut last = Instant::now();
            for line in r.lines() {
                let line = line?;
                let m: ResultJson = serde_json::from_str(&line)
                    .map_err(|e| std::io::Error::other(e.to_string()))?;
                std::hint::black_box(&m);
                last = Instant::now();
                first.get_or_insert(last);
                n += 1;
            }
            let seconds = first.map_or(0.0, |f| last.duration_since(f).as_secs_f64());
            Ok(JsonSocket {
                samples: n,
                seconds,
                samples_per_s: if seconds > 0.0 {
                    (n - 1) as f64 / seconds
                } else {
                    0.0
                },
            })
        });
        // The server: this thread.
        let served = (|| -> Result<(), BenchError> {
            let (input, _) = in_listener.accept().map_err(|e| io("json-in.sock", e))?;
            let (output, _) = out_listener.accept().map_err(|e| io("json-out.sock", e))?;
            let reader = BufReader::with_capacity(1 << 16, input);
            let mut w = BufWriter::with_capacity(1 << 16, output);
            let mut batch = Batch::with_capacity(BATCH_SAMPLES);
            let mut flush = |batch: &mut Batch, w: &mut BufWriter<UnixStream>| {
                pipeline.process(batch).map_err(|e| BenchError::Stages {
                    path: site.path.clone(),
                    reason: e.to_string(),
                })?;
                let r = &batch.results;
                for i in 0..batch.len() {
                    let m = ResultJson {
                        channel: batch.channel[i],
                        seq: batch.seq[i],
                        t_s: batch.t_s[i],
                        zenith_deg: finite(r.zenith_deg[i]),
                        azimuth_deg: finite(r.azimuth_deg[i]),
                        sighting_deg: finite(r.sighting_deg[i]),
                        heading_deg: finite(r.heading_deg[i]),
                        tilt1_deg: finite(r.tilt1_deg[i]),
                        tilt2_deg: finite(r.tilt2_deg[i]),
                        gravity: finite(r.gravity[i]),
                        field_nt: finite(r.field_nt[i]),
                        dip_deg: finite(r.dip_deg[i]),
                        flags: batch.flags[i],
                    };
                    serde_json::to_writer(&mut *w, &m)
                        .and_then(|_| w.write_all(b"\n").map_err(serde_json::Error::io))
                        .map_err(|e| io("json-out.sock", std::io::Error::other(e)))?;
                }
                batch.clear();
                Ok::<(), BenchError>(())
            };
            for line in reader.lines() {
                let line = line.map_err(|e| io("json-in.sock", e))?;
                let m: RawJson = serde_json::from_str(&line)
                    .map_err(|e| io("json-in.sock", std::io::Error::other(e)))?;
                if m.channel == 0 || m.channel > channels {
                    continue;
                }
                let s = RawSample {
                    t_s: m.t_s,
                    seq: m.seq,
                    channel: m.channel,
                    flags: 0,
                    accel_raw: [m.a1, m.a2, m.a3],
                    mag_raw: [m.m1, m.m2, m.m3],
                    gyro_raw: [f64::NAN; 3],
                    temp_c: m.temp_c,
                };
                batch.push(&inclino::convert::raw_input(&s, m.channel - 1));
                if batch.len() >= BATCH_SAMPLES {
                    flush(&mut batch, &mut w)?;
                }
            }
            if !batch.is_empty() {
                flush(&mut batch, &mut w)?;
            }
            w.flush().map_err(|e| io("json-out.sock", e))
        })();
        let produced = producer.join();
        let consumed = consumer.join();
        served?;
        produced
            .map_err(|_| BenchError::Thread("json producer"))?
            .map_err(|e| io("json-in.sock", e))?;
        let result = consumed
            .map_err(|_| BenchError::Thread("json consumer"))?
            .map_err(|e| io("json-out.sock", e))?;
        if result.samples != total {
            return Err(BenchError::Lost {
                what: "json_socket",
                expected: total,
                got: result.samples,
            });
        }
        Ok(result)
    })
}
