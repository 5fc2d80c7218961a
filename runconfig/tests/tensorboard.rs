//! The TensorBoard event files a run writes, read back with a decoder written here from the
//! format's definition (TFRecord framing, `Event` / `Summary` protobuf), not the writer's code.

use runconfig::{ConnectivityLog, ConnectivityRow, EvalLog, EvalRow, MetricsLog, MetricsRow};
use std::path::Path;

/// One decoded event: step and its (tag, value) scalars, or the file version.
#[derive(Debug, PartialEq)]
struct Event {
    step: i64,
    version: Option<String>,
    scalars: Vec<(String, f32)>,
}

// The TFRecord definition spells the mask as shifts; kept so, apart from the writer.
#[allow(clippy::manual_rotate)]
fn masked(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    ((crc >> 15) | (crc << 17)).wrapping_add(0xa282ead8)
}

fn varint(bytes: &[u8], at: &mut usize) -> u64 {
    let (mut value, mut shift) = (0u64, 0);
    loop {
        let b = bytes[*at];
        *at += 1;
        value |= u64::from(b & 0x7f) << shift;
        if b < 0x80 {
            return value;
        }
        shift += 7;
    }
}

/// Fields of one message: (field number, wire type, payload bytes or the varint/fixed value).
fn fields(bytes: &[u8]) -> Vec<(u64, u64, Vec<u8>)> {
    let mut at = 0;
    let mut out = Vec::new();
    while at < bytes.len() {
        let key = varint(bytes, &mut at);
        let (field, wire) = (key >> 3, key & 7);
        let payload = match wire {
            0 => varint(bytes, &mut at).to_le_bytes().to_vec(),
            1 => {
                at += 8;
                bytes[at - 8..at].to_vec()
            }
            2 => {
                let n = varint(bytes, &mut at) as usize;
                at += n;
                bytes[at - n..at].to_vec()
            }
            5 => {
                at += 4;
                bytes[at - 4..at].to_vec()
            }
            other => panic!("wire type {other} is not used by Event"),
        };
        out.push((field, wire, payload));
    }
    out
}

fn read_events(path: &Path) -> Vec<Event> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut at = 0;
    let mut events = Vec::new();
    while at < bytes.len() {
        let length_bytes = &bytes[at..at + 8];
        let length = u64::from_le_bytes(length_bytes.try_into().unwrap()) as usize;
        assert_eq!(u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()), masked(length_bytes), "length crc");
        let data = &bytes[at + 12..at + 12 + length];
        let crc = u32::from_le_bytes(bytes[at + 12 + length..at + 16 + length].try_into().unwrap());
        assert_eq!(crc, masked(data), "data crc");
        at += 16 + length;
        let mut event = Event { step: 0, version: None, scalars: Vec::new() };
        for (field, wire, payload) in fields(data) {
            match (field, wire) {
                (1, 1) => assert!(f64::from_le_bytes(payload.try_into().unwrap()) > 1.6e9, "wall time in seconds"),
                (2, 0) => event.step = u64::from_le_bytes(payload.try_into().unwrap()) as i64,
                (3, 2) => event.version = Some(String::from_utf8(payload).unwrap()),
                (5, 2) => {
                    for (f, _, value) in fields(&payload) {
                        assert_eq!(f, 1, "Summary.value");
                        let mut tag = String::new();
                        let mut simple = None;
                        for (g, w, p) in fields(&value) {
                            match (g, w) {
                                (1, 2) => tag = String::from_utf8(p).unwrap(),
                                (2, 5) => simple = Some(f32::from_le_bytes(p.try_into().unwrap())),
                                other => panic!("unexpected Summary.Value field {other:?}"),
                            }
                        }
                        event.scalars.push((tag, simple.expect("simple_value")));
                    }
                }
                other => panic!("unexpected Event field {other:?}"),
            }
        }
        events.push(event);
    }
    events
}

fn metrics(update: u64, loss: f64) -> MetricsRow {
    MetricsRow {
        env_step: 25_000 + update,
        update,
        qf1_loss: loss,
        qf2_loss: 2.0 * loss,
        qf1_mean: 0.5,
        qf2_mean: 0.25,
        actor_loss: -1.5,
        alpha: Some(0.2),
        log_prob: None,
        updates_per_second: 100.0,
        wall_seconds: 12.5,
        policy_lag: 3.0,
        ..MetricsRow::default()
    }
}

fn scalar(event: &Event, tag: &str) -> Option<f32> {
    event.scalars.iter().find(|(t, _)| t == tag).map(|(_, v)| *v)
}

#[test]
fn every_log_writes_its_scalars_as_tensorboard_events() {
    let dir = tempfile::tempdir().unwrap();
    let mut log = MetricsLog::create(dir.path()).unwrap();
    log.write(&metrics(1000, 0.75), &[]).unwrap();
    log.write(&metrics(2000, 0.5), &[]).unwrap();
    let events = read_events(&dir.path().join("tensorboard/learner/events.out.tfevents.anf"));
    assert_eq!(events[0].version.as_deref(), Some("brain.Event:2"), "the first event names the format");
    assert_eq!(events.len(), 3);
    assert_eq!(events[1].step, 26_000, "steps are env steps, as the learning curves");
    assert_eq!(scalar(&events[1], "learner/qf1_loss"), Some(0.75));
    assert_eq!(scalar(&events[2], "learner/qf2_loss"), Some(1.0));
    assert_eq!(scalar(&events[2], "learner/alpha"), Some(0.2));
    assert_eq!(scalar(&events[2], "learner/log_prob"), None, "an empty value is not a scalar");

    let mut eval = EvalLog::create(dir.path(), 2).unwrap();
    eval.write(&EvalRow {
        train_step: 5000,
        env_step: 30_000,
        update: 5000,
        permutation: 1,
        returns: vec![10.0, 20.0],
    })
    .unwrap();
    let events = read_events(&dir.path().join("tensorboard/eval/events.out.tfevents.anf"));
    assert_eq!(events[1].step, 30_000);
    assert_eq!(scalar(&events[1], "eval/mean_return"), Some(15.0));
    assert_eq!(scalar(&events[1], "eval/permutation"), Some(1.0));

    let mut connectivity = ConnectivityLog::create(dir.path()).unwrap();
    let row = |network| ConnectivityRow {
        env_step: 26_000,
        update: 1000,
        network,
        layer: 0,
        permutation: 0,
        mean_original: 60.5,
        mean_noise: 50.25,
        per_input: "60 61 50".to_owned(),
        original_inputs: "0 1".to_owned(),
    };
    connectivity.write(&[row("actor"), row("critic1")]).unwrap();
    let events = read_events(&dir.path().join("tensorboard/connectivity/events.out.tfevents.anf"));
    assert_eq!(scalar(&events[1], "actor/layer0/mean_original"), Some(60.5));
    assert_eq!(scalar(&events[2], "critic1/layer0/mean_noise"), Some(50.25));
}

/// A resumed run cuts its CSV logs back to the checkpoint; its event files then hold exactly
/// the rows the CSV files hold, followed by the new ones (no duplicate steps).
#[test]
fn a_resumed_run_rebuilds_its_events_from_the_csv_logs() {
    let dir = tempfile::tempdir().unwrap();
    let mut log = MetricsLog::create(dir.path()).unwrap();
    for update in [1000, 2000, 3000] {
        log.write(&metrics(update, update as f64 / 1000.0), &[]).unwrap();
    }
    drop(log);
    runconfig::truncate_logs_after(dir.path(), 27_000).unwrap();
    let mut log = MetricsLog::append(dir.path()).unwrap();
    log.write(&metrics(3000, 9.0), &[]).unwrap();
    let events = read_events(&dir.path().join("tensorboard/learner/events.out.tfevents.anf"));
    let steps: Vec<i64> = events.iter().skip(1).map(|e| e.step).collect();
    assert_eq!(steps, [26_000, 27_000, 28_000]);
    assert_eq!(scalar(&events[3], "learner/qf1_loss"), Some(9.0), "the row after the checkpoint is the new one");
    assert_eq!(scalar(&events[1], "learner/qf1_loss"), Some(1.0), "rows before it are rebuilt from metrics.csv");
    assert_eq!(scalar(&events[2], "learner/update"), Some(2000.0));
}

/// A learner of the user's own logs its scalars beside anf's: `user/<name>` columns, tagged
/// `learner/user/<name>`, live and when rebuilt from `metrics.csv` on resume.
#[test]
fn user_scalars_get_columns_and_tensorboard_tags_that_survive_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let mut log = MetricsLog::create(dir.path()).unwrap();
    let user = |grad: f64| vec![("grad_norm".to_owned(), grad), ("q_target".to_owned(), -grad)];
    log.write(&metrics(1000, 0.75), &user(3.5)).unwrap();
    log.write(&metrics(2000, 0.5), &user(1.25)).unwrap();
    drop(log);
    let mut log = MetricsLog::append(dir.path()).unwrap();
    log.write(&metrics(3000, 0.25), &user(0.5)).unwrap();
    let text = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(header[header.len() - 2..], ["user/grad_norm", "user/q_target"], "{text}");
    let last: Vec<&str> = text.lines().nth(3).unwrap().split(',').collect();
    assert_eq!((last.len(), last[last.len() - 2], last[last.len() - 1]), (header.len(), "0.5", "-0.5"));
    let events = read_events(&dir.path().join("tensorboard/learner/events.out.tfevents.anf"));
    assert_eq!(events.len(), 4);
    assert_eq!(scalar(&events[1], "learner/user/grad_norm"), Some(3.5), "rebuilt from metrics.csv");
    assert_eq!(scalar(&events[2], "learner/user/q_target"), Some(-1.25));
    assert_eq!(scalar(&events[3], "learner/user/grad_norm"), Some(0.5), "written live after the resume");
}
