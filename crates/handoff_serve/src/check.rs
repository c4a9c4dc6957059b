//! `handoff serve --check`: a smoke test of a running server against the policy it serves.
use crate::client::{health, Client};
use crate::error::{Result, ServeError};
use handoff_core::{Frame, Observation, Policy};
use handoff_learn::TrainedPolicy;
use std::path::Path;

/// Checks the server at `address` serving the run `run_dir`: `/healthz`; the metadata; actions
/// equal to [`TrainedPolicy`]'s for an image of the training size (grasp state tracked by the
/// server, then sent); a larger image of another aspect ratio; `reset`; a malformed message
/// refused on its own connection while the first one keeps being served. Returns one line per check.
pub fn check(run_dir: &Path, address: &str, api_key: Option<&str>) -> Result<Vec<String>> {
    let mut policy = TrainedPolicy::load(run_dir).map_err(|source| ServeError::Policy {
        run: run_dir.to_path_buf(),
        source,
    })?;
    let mut lines = Vec::new();
    health(address)?;
    lines.push(format!("GET /healthz on {address}: 200 OK"));
    let mut client = Client::connect(address, api_key)?;
    let [h, w] = client.metadata().image_size;
    let expected = policy.card().action_space;
    if client.metadata().action_space != expected {
        return Err(failed(
            "metadata",
            format!(
                "action space {:?}, the run's is {expected:?}",
                client.metadata().action_space
            ),
        ));
    }
    lines.push(format!(
        "metadata: {expected:?} actions, {h}x{w} images, {} Hz",
        client.metadata().control_rate_hz
    ));
    let image = pattern(w as u32, h as u32);
    for sent in [None, Some(-1.0)] {
        let reply = client.infer(&image, sent)?;
        let grasp_state = sent.unwrap_or(handoff_core::GRIPPER_OPEN);
        let local = policy
            .act(&Observation {
                image: image.clone(),
                grasp_state,
            })
            .map_err(|e| failed("local policy", e.to_string()))?
            .to_vec();
        if reply.action != local {
            return Err(failed(
                "actions",
                format!("server {:?}, TrainedPolicy {local:?}", reply.action),
            ));
        }
        lines.push(format!("{w}x{h} image, grasp state {grasp_state:+}: action {:?} equals TrainedPolicy's ({:.2} ms forward)", reply.action, reply.timing.infer_ms));
    }
    let large = client.infer(&pattern(2 * w as u32 + 40, 2 * h as u32), None)?;
    let bounded = large.action.iter().all(|v| (-1.0..=1.0).contains(v));
    if large.action.len() != expected.dim() || !bounded {
        return Err(failed(
            "resized image",
            format!("action {:?}", large.action),
        ));
    }
    lines.push(format!(
        "{}x{} image (cropped and resized): action {:?}",
        2 * w + 40,
        2 * h,
        large.action
    ));
    client.reset()?;
    lines.push("reset: acknowledged".into());
    lines.push(refused_elsewhere(address, api_key)?);
    client.infer(&image, None)?;
    lines.push("the first connection is still served".into());
    client.close()?;
    Ok(lines)
}

fn refused_elsewhere(address: &str, api_key: Option<&str>) -> Result<String> {
    let mut other = Client::connect(address, api_key)?;
    match other.exchange(&[0x81, 0xa5, b'x']) {
        Err(ServeError::Refused { text, close_code }) => Ok(format!(
            "malformed message on a second connection: refused ({close_code:?}): {text}"
        )),
        Ok(_) => Err(failed("malformed message", "was answered".into())),
        Err(e) => Err(failed("malformed message", format!("no error frame: {e}"))),
    }
}

fn failed(what: &'static str, reason: String) -> ServeError {
    ServeError::Check { what, reason }
}

/// A deterministic colourful image.
fn pattern(width: u32, height: u32) -> Frame {
    let mut frame = Frame::black(width, height);
    for y in 0..height {
        for x in 0..width {
            frame.set(
                x,
                y,
                [
                    (x * 7 % 256) as u8,
                    (y * 5 % 256) as u8,
                    ((x + y) * 3 % 256) as u8,
                ],
            );
        }
    }
    frame
}
