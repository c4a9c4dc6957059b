//! The messages of the OpenPI websocket protocol as handoff speaks it, typed on both sides.
//!
//! - server → client, once, first: the [`Metadata`] map.
//! - client → server: an observation map ([`Request::Observe`]) with [`WRIST_IMAGE`] (a `|u1`
//!   numpy array `[height, width, 3]`) and, optionally, [`GRASP_STATE`] (a number: -1 closed,
//!   +1 open); or `{"reset": true}` ([`Request::Reset`], a handoff extension).
//! - server → client: one map per request: [`ACTIONS`] (a `<f4` array `[1, action_dim]`, a
//!   chunk of one step, as OpenPI policies return `[horizon, action_dim]`), `grasp_state` (the
//!   one the policy was fed) and [`SERVER_TIMING`]; or `{"reset": true}`.
//! - a refused message: a text frame with the reason, then a close with an error code.
use crate::error::{Result, ServeError};
use crate::numpy::{self, key_bytes, lookup, NdArray};
use handoff_core::{ActionSpace, Frame};
use rmpv::Value;
use serde::{Deserialize, Serialize};

/// The wrist image key: a `|u1` array `[height, width, 3]` (RGB), any size.
pub const WRIST_IMAGE: &str = "observation/wrist_image";
/// The optional grasp state key: -1 (closed) to +1 (open); without it the server uses its own
/// previous gripper action on this connection.
pub const GRASP_STATE: &str = "observation/grasp_state";
/// The reset key (`{"reset": true}`): forget this connection's previous gripper action.
pub const RESET: &str = "reset";
/// The action chunk key of a reply.
pub const ACTIONS: &str = "actions";
/// The timing map key of a reply (as OpenPI's server writes it).
pub const SERVER_TIMING: &str = "server_timing";
/// How deep a message may nest (an observation nests three levels).
const MAX_DEPTH: usize = 16;

/// One observation as a client sends it.
#[derive(Clone, Debug, PartialEq)]
pub struct RemoteObservation {
    /// The wrist image, unmasked, any size.
    pub image: Frame,
    /// The grasp state, where the client knows it.
    pub grasp_state: Option<f32>,
}

/// A message from the client.
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// Act on this observation.
    Observe(RemoteObservation),
    /// Forget the connection's state (its previous gripper action).
    Reset,
}

impl Request {
    /// The msgpack bytes of this request, as openpi-client would pack them.
    pub fn encode(&self) -> Vec<u8> {
        let map = match self {
            Request::Reset => vec![(Value::from(RESET), Value::Boolean(true))],
            Request::Observe(o) => observation_entries(o),
        };
        pack(&Value::Map(map))
    }

    /// Reads a request; every way a message can be wrong is an error naming the field.
    pub fn decode(bytes: &[u8]) -> Result<Request> {
        let value = unpack(bytes)?;
        let entries = top_level(&value)?;
        if let Some(reset) = lookup(entries, RESET) {
            return match (reset, entries.len()) {
                (Value::Boolean(true), 1) => Ok(Request::Reset),
                (Value::Boolean(true), _) => Err(ServeError::message(
                    RESET,
                    "a reset message holds no other key",
                )),
                _ => Err(ServeError::message(RESET, "is not `true`")),
            };
        }
        refuse_unknown_keys(entries)?;
        let image = lookup(entries, WRIST_IMAGE)
            .ok_or_else(|| ServeError::message(WRIST_IMAGE, "is missing"))?;
        let grasp_state = lookup(entries, GRASP_STATE).map(grasp_state).transpose()?;
        Ok(Request::Observe(RemoteObservation {
            image: wrist_image(image)?,
            grasp_state,
        }))
    }
}

fn observation_entries(o: &RemoteObservation) -> Vec<(Value, Value)> {
    let [w, h] = [o.image.width(), o.image.height()].map(|n| n as usize);
    let image = NdArray::u8(vec![h, w, 3], o.image.pixels().to_vec());
    let mut map = vec![(Value::from(WRIST_IMAGE), image.to_value())];
    if let Some(g) = o.grasp_state {
        let g = numpy::scalar_value(Value::F64(g as f64), numpy::Dtype::F64);
        map.push((Value::from(GRASP_STATE), g));
    }
    map
}

fn refuse_unknown_keys(entries: &[(Value, Value)]) -> Result<()> {
    for (k, _) in entries {
        let name = key_bytes(k).map(String::from_utf8_lossy);
        match name.as_deref() {
            Some(WRIST_IMAGE | GRASP_STATE) => {}
            Some(other) => {
                return Err(ServeError::message(
                    other,
                    format!(
                        "is not read by this policy (it reads `{WRIST_IMAGE}` and `{GRASP_STATE}`)"
                    ),
                ))
            }
            None => {
                return Err(ServeError::message(
                    "message",
                    "has a key that is not a string",
                ))
            }
        }
    }
    Ok(())
}

fn wrist_image(value: &Value) -> Result<Frame> {
    let array = NdArray::from_value(value, WRIST_IMAGE)?;
    if array.dtype != numpy::Dtype::U8 {
        let reason = format!("dtype is {}, not |u1 (uint8)", array.dtype.as_numpy());
        return Err(ServeError::message(WRIST_IMAGE, reason));
    }
    let (h, w) = match array.shape[..] {
        [h, w, 3] if h > 0 && w > 0 => (h, w),
        _ => {
            let reason = format!("shape is {:?}, not [height, width, 3]", array.shape);
            return Err(ServeError::message(WRIST_IMAGE, reason));
        }
    };
    let side =
        |n: usize| u32::try_from(n).map_err(|_| ServeError::message(WRIST_IMAGE, "too large"));
    Frame::new(side(w)?, side(h)?, array.data)
        .map_err(|e| ServeError::message(WRIST_IMAGE, e.to_string()))
}

fn grasp_state(value: &Value) -> Result<f32> {
    let g = numpy::number(value, GRASP_STATE)?;
    match g.is_finite() && (-1.0..=1.0).contains(&g) {
        true => Ok(g as f32),
        false => Err(ServeError::message(
            GRASP_STATE,
            format!("{g} is not within [-1, 1] (-1 closed, +1 open)"),
        )),
    }
}

/// Where the time of one request went, in milliseconds (sent as [`SERVER_TIMING`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServerTiming {
    /// The forward pass of the batch this request was in.
    pub infer_ms: f64,
    /// Waiting for the batch to fill and for the network to be free.
    pub queue_ms: f64,
    /// Decoding the message and resizing the image.
    pub decode_ms: f64,
    /// Requests in that forward pass.
    pub batch_size: usize,
    /// The whole of the previous request on this connection, reply sent (none for the first).
    pub prev_total_ms: Option<f64>,
}

/// The answer to one observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// The action: clamped to [-1, 1], the gripper binarized to ±1, as in evaluation.
    pub action: Vec<f32>,
    /// The grasp state the policy was fed.
    pub grasp_state: f32,
    /// Server timing.
    pub timing: ServerTiming,
}

/// A message from the server after the metadata.
#[derive(Clone, Debug, PartialEq)]
pub enum Response {
    /// The action for an observation.
    Action(Reply),
    /// A reset was done.
    Reset,
}

impl Response {
    /// The msgpack bytes of this response.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Response::Reset => pack(&Value::Map(vec![(
                Value::from(RESET),
                Value::Boolean(true),
            )])),
            Response::Action(r) => pack(&reply_value(r)),
        }
    }

    /// Reads a response.
    pub fn decode(bytes: &[u8]) -> Result<Response> {
        let value = unpack(bytes)?;
        let entries = top_level(&value)?;
        if matches!(lookup(entries, RESET), Some(Value::Boolean(true))) {
            return Ok(Response::Reset);
        }
        let actions =
            lookup(entries, ACTIONS).ok_or_else(|| ServeError::message(ACTIONS, "is missing"))?;
        let actions = NdArray::from_value(actions, ACTIONS)?;
        if actions.dtype != numpy::Dtype::F32 || actions.shape.len() != 2 || actions.shape[0] != 1 {
            let reason = format!(
                "is {} {:?}, not <f4 [1, dim]",
                actions.dtype.as_numpy(),
                actions.shape
            );
            return Err(ServeError::message(ACTIONS, reason));
        }
        let grasp = lookup(entries, "grasp_state")
            .ok_or_else(|| ServeError::message("grasp_state", "is missing"))?;
        Ok(Response::Action(Reply {
            action: actions.to_f64().into_iter().map(|v| v as f32).collect(),
            grasp_state: numpy::number(grasp, "grasp_state")? as f32,
            timing: timing(entries)?,
        }))
    }
}

fn reply_value(r: &Reply) -> Value {
    let actions = NdArray::f32(vec![1, r.action.len()], &r.action);
    let t = &r.timing;
    let mut timing = vec![
        (Value::from("infer_ms"), Value::F64(t.infer_ms)),
        (Value::from("queue_ms"), Value::F64(t.queue_ms)),
        (Value::from("decode_ms"), Value::F64(t.decode_ms)),
        (Value::from("batch_size"), Value::from(t.batch_size as u64)),
    ];
    if let Some(p) = t.prev_total_ms {
        timing.push((Value::from("prev_total_ms"), Value::F64(p)));
    }
    Value::Map(vec![
        (Value::from(ACTIONS), actions.to_value()),
        (Value::from("grasp_state"), Value::F64(r.grasp_state as f64)),
        (Value::from(SERVER_TIMING), Value::Map(timing)),
    ])
}

fn timing(entries: &[(Value, Value)]) -> Result<ServerTiming> {
    let map = lookup(entries, SERVER_TIMING)
        .and_then(Value::as_map)
        .ok_or_else(|| ServeError::message(SERVER_TIMING, "is missing or not a map"))?;
    let get = |name: &str| {
        let field = format!("{SERVER_TIMING}.{name}");
        let value = lookup(map, name).ok_or_else(|| ServeError::message(&field, "is missing"))?;
        numpy::number(value, &field)
    };
    let prev_total_ms = match lookup(map, "prev_total_ms") {
        Some(v) => Some(numpy::number(v, "server_timing.prev_total_ms")?),
        None => None,
    };
    Ok(ServerTiming {
        infer_ms: get("infer_ms")?,
        queue_ms: get("queue_ms")?,
        decode_ms: get("decode_ms")?,
        batch_size: get("batch_size")? as usize,
        prev_total_ms,
    })
}

/// What the server sends first: what the policy expects and does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// `"handoff"`.
    pub server: String,
    /// The action space of the policy.
    pub action_space: ActionSpace,
    /// The names of the action components, in order.
    pub action_names: Vec<String>,
    /// Steps per reply (1: each reply is a chunk `[1, action_dim]`).
    pub action_horizon: usize,
    /// The control rate the policy was trained at, in Hz.
    pub control_rate_hz: f64,
    /// The image size the network takes, `[height, width]`; other sizes are center-cropped to
    /// its aspect ratio and resized (bilinear).
    pub image_size: [usize; 2],
    /// The fraction of rows, from the top, zeroed before the network sees the image.
    pub mask_top_fraction: f64,
    /// Whether the policy reads the grasp state.
    pub grasp_state_input: bool,
    /// The run's `model.toml`, as a map.
    pub model_card: serde_json::Value,
    /// The tasks the policy was trained on (none for a run that did not record them).
    pub trained_tasks: Option<Vec<String>>,
    /// The largest forward-pass batch.
    pub max_batch: usize,
    /// How long a batch waits for more requests, in ms.
    pub max_wait_ms: f64,
    /// The largest message accepted, in bytes.
    pub max_message_bytes: usize,
}

impl Metadata {
    /// The msgpack bytes (a map with text keys).
    pub fn encode(&self) -> Vec<u8> {
        let json = serde_json::to_value(self).expect("metadata serializes to JSON");
        pack(&json_to_msgpack(&json))
    }

    /// Reads the metadata message.
    pub fn decode(bytes: &[u8]) -> Result<Metadata> {
        let json = msgpack_to_json(&unpack(bytes)?)?;
        serde_json::from_value(json).map_err(|e| ServeError::message("metadata", e.to_string()))
    }
}

fn json_to_msgpack(json: &serde_json::Value) -> Value {
    use serde_json::Value as J;
    match json {
        J::Null => Value::Nil,
        J::Bool(b) => Value::Boolean(*b),
        J::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => Value::from(u),
            (None, Some(i)) => Value::from(i),
            _ => Value::F64(n.as_f64().unwrap_or(f64::NAN)),
        },
        J::String(s) => Value::from(s.as_str()),
        J::Array(items) => Value::Array(items.iter().map(json_to_msgpack).collect()),
        J::Object(map) => Value::Map(
            map.iter()
                .map(|(k, v)| (Value::from(k.as_str()), json_to_msgpack(v)))
                .collect(),
        ),
    }
}

fn msgpack_to_json(value: &Value) -> Result<serde_json::Value> {
    use serde_json::Value as J;
    let unsupported = || ServeError::message("metadata", format!("holds {value}, not JSON-like"));
    Ok(match value {
        Value::Nil => J::Null,
        Value::Boolean(b) => J::Bool(*b),
        Value::Integer(i) => match (i.as_u64(), i.as_i64()) {
            (Some(u), _) => J::from(u),
            (None, Some(i)) => J::from(i),
            _ => return Err(unsupported()),
        },
        Value::F32(f) => J::from(*f as f64),
        Value::F64(f) => J::from(*f),
        Value::String(s) => J::from(s.as_str().ok_or_else(unsupported)?),
        Value::Array(items) => J::Array(items.iter().map(msgpack_to_json).collect::<Result<_>>()?),
        Value::Map(entries) => J::Object(
            entries
                .iter()
                .map(|(k, v)| {
                    let k = k.as_str().ok_or_else(unsupported)?.to_string();
                    Ok((k, msgpack_to_json(v)?))
                })
                .collect::<Result<_>>()?,
        ),
        Value::Binary(_) | Value::Ext(..) => return Err(unsupported()),
    })
}

/// msgpack bytes of `value`.
fn pack(value: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    rmpv::encode::write_value(&mut out, value).expect("writing msgpack into a Vec cannot fail");
    out
}

/// One msgpack value filling `bytes` exactly.
fn unpack(bytes: &[u8]) -> Result<Value> {
    let mut rest = bytes;
    let value = rmpv::decode::read_value_with_max_depth(&mut rest, MAX_DEPTH)
        .map_err(|e| ServeError::message("message", format!("is not valid msgpack: {e}")))?;
    match rest.is_empty() {
        true => Ok(value),
        false => Err(ServeError::message(
            "message",
            format!("has {} bytes after its msgpack value", rest.len()),
        )),
    }
}

fn top_level(value: &Value) -> Result<&[(Value, Value)]> {
    value
        .as_map()
        .map(Vec::as_slice)
        .ok_or_else(|| ServeError::message("message", "is not a msgpack map"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observation(w: u32, h: u32, grasp_state: Option<f32>) -> RemoteObservation {
        let pixels = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        RemoteObservation {
            image: Frame::new(w, h, pixels).unwrap(),
            grasp_state,
        }
    }

    #[test]
    fn requests_round_trip() {
        for request in [
            Request::Reset,
            Request::Observe(observation(5, 3, None)),
            Request::Observe(observation(2, 7, Some(-1.0))),
        ] {
            assert_eq!(Request::decode(&request.encode()).unwrap(), request);
        }
    }

    #[test]
    fn replies_round_trip() {
        let timing = ServerTiming {
            infer_ms: 1.5,
            queue_ms: 0.25,
            decode_ms: 0.125,
            batch_size: 3,
            prev_total_ms: Some(2.0),
        };
        let reply = Response::Action(Reply {
            action: vec![0.5, -0.25, 1.0, -1.0],
            grasp_state: 1.0,
            timing,
        });
        assert_eq!(Response::decode(&reply.encode()).unwrap(), reply);
        assert_eq!(
            Response::decode(&Response::Reset.encode()).unwrap(),
            Response::Reset
        );
    }

    fn refusal(value: Value) -> String {
        Request::decode(&pack(&value)).unwrap_err().to_string()
    }

    fn with_image(image: Value, extra: Vec<(Value, Value)>) -> Value {
        let mut map = vec![(Value::from(WRIST_IMAGE), image)];
        map.extend(extra);
        Value::Map(map)
    }

    #[test]
    fn each_bad_request_names_what_is_wrong() {
        let good = NdArray::u8(vec![2, 2, 3], vec![0; 12]);
        let float = NdArray::f32(vec![2, 2, 3], &[0.0; 12]);
        let flat = NdArray::u8(vec![4, 3], vec![0; 12]);
        let grasp = |v: Value| vec![(Value::from(GRASP_STATE), v)];
        let cases = [
            (Value::from(3), "not a msgpack map"),
            (Value::Map(vec![]), "is missing"),
            (with_image(float.to_value(), vec![]), "not |u1"),
            (
                with_image(flat.to_value(), vec![]),
                "not [height, width, 3]",
            ),
            (with_image(Value::from("x"), vec![]), "not a numpy array"),
            (
                with_image(good.to_value(), grasp(Value::F64(f64::NAN))),
                "not within [-1, 1]",
            ),
            (
                with_image(good.to_value(), grasp(Value::F64(2.0))),
                "not within [-1, 1]",
            ),
            (
                with_image(good.to_value(), grasp(Value::from("open"))),
                "is not a number",
            ),
            (
                with_image(
                    good.to_value(),
                    vec![(Value::from("prompt"), Value::from("x"))],
                ),
                "`prompt`",
            ),
            (
                Value::Map(vec![(Value::from(RESET), Value::from(1))]),
                "is not `true`",
            ),
        ];
        for (value, expected) in cases {
            let err = refusal(value);
            assert!(err.contains(expected), "{err:?} lacks {expected:?}");
        }
    }

    #[test]
    fn malformed_msgpack_and_trailing_bytes_are_refused() {
        let err = Request::decode(&[0x81, 0xa5, b'x'])
            .unwrap_err()
            .to_string();
        assert!(err.contains("not valid msgpack"), "{err}");
        let mut bytes = Request::Reset.encode();
        bytes.push(0);
        let err = Request::decode(&bytes).unwrap_err().to_string();
        assert!(err.contains("after its msgpack value"), "{err}");
        // A 32-bit length with nothing behind it: refused without allocating it.
        let err = Request::decode(&[0xc6, 0xff, 0xff, 0xff, 0xff])
            .unwrap_err()
            .to_string();
        assert!(err.contains("not valid msgpack"), "{err}");
    }

    #[test]
    fn metadata_round_trips() {
        let metadata = Metadata {
            server: "handoff".into(),
            action_space: ActionSpace::Position,
            action_names: vec!["delta_x".into()],
            action_horizon: 1,
            control_rate_hz: 5.0,
            image_size: [24, 32],
            mask_top_fraction: 0.25,
            grasp_state_input: true,
            model_card: serde_json::json!({"kind": "bc_policy", "mask": {"top_fraction": 0.25}}),
            trained_tasks: None,
            max_batch: 8,
            max_wait_ms: 2.0,
            max_message_bytes: 1 << 20,
        };
        assert_eq!(Metadata::decode(&metadata.encode()).unwrap(), metadata);
    }
}
