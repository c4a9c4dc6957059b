//! The server against a tiny trained BC run, over loopback: actions equal `TrainedPolicy`'s,
//! bad messages are refused on their own connection, the API key, `/healthz` and shutdown.
mod common;

use common::*;
use handoff_core::{grasp_state_from_previous, Action, Frame, Observation, Policy};
use handoff_learn::TrainedPolicy;
use handoff_serve::numpy::NdArray;
use handoff_serve::protocol::{GRASP_STATE, WRIST_IMAGE};
use handoff_serve::{
    health, ApiKey, BackgroundServer, BatchConfig, Client, ServeConfig, ServeError,
};
use rmpv::Value;
use std::path::Path;
use std::time::Duration;

fn config() -> ServeConfig {
    ServeConfig::new("127.0.0.1:0".parse().unwrap(), 10.0)
}

fn start(run: &Path, config: ServeConfig) -> (BackgroundServer, String) {
    let server = BackgroundServer::start(run, config).unwrap();
    let addr = server.addr().to_string();
    (server, addr)
}

fn act(policy: &mut TrainedPolicy, image: &Frame, grasp_state: f32) -> Action {
    let observation = Observation {
        image: image.clone(),
        grasp_state,
    };
    policy.act(&observation).unwrap()
}

#[test]
fn a_client_gets_the_actions_of_trained_policy_with_the_grasp_state_tracked_by_the_server() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut policy = TrainedPolicy::load(&run).unwrap();
    let (server, addr) = start(&run, config());
    let mut client = Client::connect(&addr, None).unwrap();
    let metadata = client.metadata().clone();
    assert_eq!(metadata.image_size, [SIZE as usize; 2]);
    assert_eq!(metadata.action_space, policy.card().action_space);
    assert_eq!(metadata.control_rate_hz, 10.0);
    assert_eq!(metadata.mask_top_fraction, 0.25);
    assert_eq!(metadata.trained_tasks, Some(vec!["square".to_string()]));
    assert_eq!(metadata.model_card["kind"], "bc_policy");

    let mut previous: Option<Action> = None;
    for observation in observations(&data).iter().take(20) {
        let reply = client.infer(&observation.image, None).unwrap();
        let grasp_state = grasp_state_from_previous(previous.as_ref());
        let expected = act(&mut policy, &observation.image, grasp_state);
        assert_eq!(reply.grasp_state, grasp_state);
        assert_eq!(reply.action, expected.to_vec());
        assert!(reply.action[3] == 1.0 || reply.action[3] == -1.0);
        assert_eq!(reply.timing.batch_size, 1);
        previous = Some(expected);
    }
    // A grasp state sent by the client is the one used.
    for observation in observations(&data).iter().skip(20).take(10) {
        let reply = client
            .infer(&observation.image, Some(observation.grasp_state))
            .unwrap();
        let expected = act(&mut policy, &observation.image, observation.grasp_state);
        assert_eq!(reply.action, expected.to_vec());
    }
    client.close().unwrap();
    let report = server.stop().unwrap();
    assert_eq!(
        (report.connections, report.requests, report.refused_messages),
        (1, 30, 0)
    );
}

#[test]
fn reset_forgets_the_previous_gripper_action() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut policy = TrainedPolicy::load(&run).unwrap();
    let closing = observations(&data)
        .into_iter()
        .map(|o| o.image)
        .find(|image| act(&mut policy, image, -1.0).closes())
        .expect("the toy policy closes the gripper somewhere");
    let (_server, addr) = start(&run, config());
    let mut client = Client::connect(&addr, None).unwrap();
    assert!(client.infer(&closing, Some(-1.0)).unwrap().action[3] < 0.0);
    assert_eq!(client.infer(&closing, None).unwrap().grasp_state, -1.0);
    client.reset().unwrap();
    let reply = client.infer(&closing, None).unwrap();
    assert_eq!(reply.grasp_state, 1.0);
    assert_eq!(reply.action, act(&mut policy, &closing, 1.0).to_vec());
    // Every connection starts open.
    let mut other = Client::connect(&addr, None).unwrap();
    assert_eq!(other.infer(&closing, None).unwrap().grasp_state, 1.0);
}

#[test]
fn an_image_of_another_size_is_center_cropped_and_resized() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut policy = TrainedPolicy::load(&run).unwrap();
    let (_server, addr) = start(&run, config());
    let mut client = Client::connect(&addr, None).unwrap();
    let image = &observations(&data)[3].image;
    // 10 white columns either side: the center crop is exactly the training image.
    let mut wide = Frame::new(
        SIZE + 20,
        SIZE,
        vec![255; ((SIZE + 20) * SIZE * 3) as usize],
    )
    .unwrap();
    for y in 0..SIZE {
        for x in 0..SIZE {
            wide.set(x + 10, y, image.get(x, y));
        }
    }
    let reply = client.infer(&wide, Some(1.0)).unwrap();
    assert_eq!(reply.action, act(&mut policy, image, 1.0).to_vec());
    // Twice the size, each pixel doubled: resized back, the action is the policy's on the result.
    let mut double = Frame::black(2 * SIZE, 2 * SIZE);
    for y in 0..2 * SIZE {
        for x in 0..2 * SIZE {
            double.set(x, y, image.get(x / 2, y / 2));
        }
    }
    let resized = handoff_serve::resize::fit(double.clone(), [SIZE, SIZE]);
    let reply = client.infer(&double, Some(1.0)).unwrap();
    assert_eq!(reply.action, act(&mut policy, &resized, 1.0).to_vec());
}

#[test]
fn concurrent_clients_are_batched_and_each_gets_its_own_actions() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut config = config();
    config.batching = BatchConfig {
        max_batch: 4,
        max_wait: Duration::from_millis(50),
    };
    let (server, addr) = start(&run, config);
    let all = observations(&data);
    let clients = 6;
    let per_client = 8;
    // Connect every client first so that the batches see them all open.
    let connected: Vec<Client> = (0..clients)
        .map(|_| Client::connect(&addr, None).unwrap())
        .collect();
    let replies: Vec<Vec<_>> = std::thread::scope(|scope| {
        let handles: Vec<_> = connected
            .into_iter()
            .enumerate()
            .map(|(c, mut client)| {
                let mine: Vec<Observation> = all
                    .iter()
                    .skip(c * per_client)
                    .take(per_client)
                    .cloned()
                    .collect();
                scope.spawn(move || {
                    mine.iter()
                        .map(|o| {
                            (
                                o.clone(),
                                client.infer(&o.image, Some(o.grasp_state)).unwrap(),
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut policy = TrainedPolicy::load(&run).unwrap();
    let mut largest_batch = 0;
    for (observation, reply) in replies.iter().flatten() {
        let expected = act(&mut policy, &observation.image, observation.grasp_state).to_vec();
        // Batch norm runs on its running statistics, so a row's output does not depend on the
        // other rows of its batch, up to float rounding (kernels may sum in another order for
        // another batch size); a reply meant for another observation differs far more.
        assert_eq!(reply.action[3], expected[3], "gripper");
        for (got, want) in reply.action.iter().zip(&expected) {
            assert!((got - want).abs() <= 1e-5, "batched {got} vs alone {want}");
        }
        largest_batch = largest_batch.max(reply.timing.batch_size);
        assert!(reply.timing.batch_size <= 4);
    }
    assert!(largest_batch > 1, "six clients at once were never batched");
    assert_eq!(server.stop().unwrap().requests, clients * per_client);
}

fn observation_bytes(image: Value, extra: Vec<(Value, Value)>) -> Vec<u8> {
    let mut map = vec![(Value::from(WRIST_IMAGE), image)];
    map.extend(extra);
    let mut out = Vec::new();
    rmpv::encode::write_value(&mut out, &Value::Map(map)).unwrap();
    out
}

fn missing_image() -> Vec<u8> {
    let map = Value::Map(vec![(Value::from(GRASP_STATE), Value::F64(1.0))]);
    let mut out = Vec::new();
    rmpv::encode::write_value(&mut out, &map).unwrap();
    out
}

fn refusal(addr: &str, bytes: &[u8]) -> (String, Option<u16>) {
    let mut client = Client::connect(addr, None).unwrap();
    match client.exchange(bytes) {
        Err(ServeError::Refused { text, close_code }) => (text, close_code),
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn each_bad_message_gets_its_error_and_close_and_the_server_keeps_serving_others() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut config = config();
    config.max_message_bytes = 64 * 1024;
    let (server, addr) = start(&run, config);
    let image = observations(&data)[0].image.clone();
    let mut steady = Client::connect(&addr, None).unwrap();
    let expected = steady.infer(&image, Some(1.0)).unwrap().action;

    let good = NdArray::u8(
        vec![SIZE as usize, SIZE as usize, 3],
        image.pixels().to_vec(),
    );
    let floats = NdArray::f32(
        vec![SIZE as usize, SIZE as usize, 3],
        &vec![0.5; (SIZE * SIZE * 3) as usize],
    );
    let gray = NdArray::u8(
        vec![SIZE as usize, SIZE as usize],
        vec![9; (SIZE * SIZE) as usize],
    );
    let nan = vec![(Value::from(GRASP_STATE), Value::F64(f64::NAN))];
    let big = 300usize;
    let oversize = NdArray::u8(vec![big, big, 3], vec![0; big * big * 3]);
    let cases: Vec<(&str, Vec<u8>, &str, u16)> = vec![
        (
            "malformed msgpack",
            vec![0x81, 0xa5, b'x'],
            "not valid msgpack",
            1007,
        ),
        (
            "truncated msgpack",
            observation_bytes(good.to_value(), vec![])[..50].to_vec(),
            "not valid msgpack",
            1007,
        ),
        (
            "wrong dtype",
            observation_bytes(floats.to_value(), vec![]),
            "not |u1",
            1007,
        ),
        (
            "wrong shape",
            observation_bytes(gray.to_value(), vec![]),
            "not [height, width, 3]",
            1007,
        ),
        (
            "NaN grasp state",
            observation_bytes(good.to_value(), nan),
            "NaN is not within",
            1007,
        ),
        (
            "missing key",
            missing_image(),
            "`observation/wrist_image`: is missing",
            1007,
        ),
        (
            "oversize",
            observation_bytes(oversize.to_value(), vec![]),
            "too large",
            1009,
        ),
    ];
    for (name, bytes, expected_text, expected_code) in &cases {
        let (text, code) = refusal(&addr, bytes);
        assert!(
            text.contains(expected_text),
            "{name}: {text:?} lacks {expected_text:?}"
        );
        assert_eq!(code, Some(*expected_code), "{name}: {text}");
        // The steady connection is still served, with the same answer.
        assert_eq!(
            steady.infer(&image, Some(1.0)).unwrap().action,
            expected,
            "after {name}"
        );
    }
    // A text frame.
    let (mut raw, _) = tungstenite::connect(format!("ws://{addr}/")).unwrap();
    raw.read().unwrap(); // metadata
    raw.send(tungstenite::Message::text("{}")).unwrap();
    let text = raw.read().unwrap();
    assert!(
        text.to_text().unwrap().contains("binary msgpack"),
        "{text:?}"
    );
    match raw.read().unwrap() {
        tungstenite::Message::Close(Some(frame)) => assert_eq!(u16::from(frame.code), 1003),
        other => panic!("expected a close, got {other:?}"),
    }
    assert_eq!(steady.infer(&image, Some(1.0)).unwrap().action, expected);
    let report = server.stop().unwrap();
    assert_eq!(report.refused_messages, cases.len() + 1);
}

#[test]
fn the_api_key_is_checked_before_the_upgrade_and_healthz_answers_on_the_same_port() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let key_file = dir.path().join("key");
    std::fs::write(&key_file, "s3cret-key\n").unwrap();
    let mut config = config();
    config.api_key = Some(ApiKey::from_file(&key_file).unwrap());
    let (server, addr) = start(&run, config);
    health(&addr).unwrap();
    for key in [None, Some("wrong"), Some("s3cret-key-longer"), Some("")] {
        match Client::connect(&addr, key) {
            Err(ServeError::Handshake { status, body }) => {
                assert_eq!(status, 401, "{key:?}");
                assert!(body.contains("API key"), "{body}");
            }
            Err(e) => panic!("{key:?}: expected HTTP 401, got {e}"),
            Ok(_) => panic!("{key:?}: admitted"),
        }
    }
    let mut client = Client::connect(&addr, Some("s3cret-key")).unwrap();
    client.infer(&observations(&data)[0].image, None).unwrap();
    // A plain HTTP request that is no upgrade is told what this is.
    let mut raw = std::net::TcpStream::connect(&addr).unwrap();
    use std::io::{Read, Write};
    raw.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut response = String::new();
    raw.read_to_string(&mut response).unwrap();
    assert!(response.starts_with("HTTP/1.1 426"), "{response}");
    assert_eq!(server.stop().unwrap().refused_handshakes, 5);
    assert!(ApiKey::new("  ").is_err());
    assert!(ApiKey::new("has space").is_err());
}

#[test]
fn shutdown_answers_the_request_in_flight_then_closes_with_going_away() {
    let dir = tempfile::tempdir().unwrap();
    let (run, data) = tiny_run(dir.path());
    let mut config = config();
    // Two connections open and a long batching wait: a request sits in the batcher for 1 s,
    // long enough that the stop 100 ms in lands while it waits even on a loaded machine.
    config.batching = BatchConfig {
        max_batch: 8,
        max_wait: Duration::from_millis(1000),
    };
    let (server, addr) = start(&run, config);
    let _idle = Client::connect(&addr, None).unwrap();
    let mut client = Client::connect(&addr, None).unwrap();
    let image = observations(&data)[0].image.clone();
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        server.stop().unwrap()
    });
    let reply = client.infer(&image, None).unwrap();
    assert!(reply.timing.queue_ms >= 100.0, "{:?}", reply.timing);
    match client.infer(&image, None) {
        Err(ServeError::Refused { close_code, .. }) => assert_eq!(close_code, Some(1001)),
        Err(ServeError::WebSocket { .. }) => {}
        other => panic!("expected the connection closed, got {other:?}"),
    }
    drop(client);
    drop(_idle);
    let report = stopper.join().unwrap();
    assert_eq!(report.requests, 1);
    assert!(health(&addr).is_err(), "still listening after shutdown");
}

#[test]
fn a_run_folder_that_is_no_bc_policy_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let err = BackgroundServer::start(&dir.path().join("missing"), config()).unwrap_err();
    assert!(matches!(err, ServeError::Policy { .. }), "{err}");
    let mut bad = config();
    bad.batching.max_batch = 0;
    let err = BackgroundServer::start(dir.path(), bad).unwrap_err();
    assert!(err.to_string().contains("max_batch"), "{err}");
}

#[test]
fn the_self_check_passes() {
    let dir = tempfile::tempdir().unwrap();
    let (run, _) = tiny_run(dir.path());
    let (server, addr) = start(&run, config());
    let lines = handoff_serve::check(&run, &addr, None).unwrap();
    assert!(
        lines.iter().any(|l| l.contains("equals TrainedPolicy's")),
        "{lines:?}"
    );
    assert_eq!(server.stop().unwrap().refused_messages, 1);
}
