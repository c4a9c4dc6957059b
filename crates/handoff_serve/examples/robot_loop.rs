//! A robot's control loop against `handoff serve`: connect, read the metadata, then at the
//! policy's control rate grab a wrist image, ask for an action and apply it.
//!
//! ```text
//! handoff serve --policy runs/bc &                     # on the policy machine
//! cargo run -p handoff_serve --example robot_loop -- 127.0.0.1:8000 [steps]
//! ```
//!
//! The camera and the arm here are stand-ins (a moving gradient, a print); replace `grab` and
//! `apply` with the robot's own. The grasp state is left to the server (its previous gripper
//! action); a robot that senses its gripper sends `Some(-1.0 or 1.0)` instead of `None`.
use handoff_core::Frame;
use handoff_serve::Client;
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let address = args.next().unwrap_or_else(|| "127.0.0.1:8000".into());
    let steps: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(25);
    let key = std::env::var("HANDOFF_API_KEY").ok();
    let mut client = Client::connect(&address, key.as_deref())?;
    let metadata = client.metadata().clone();
    println!(
        "{address}: {:?} actions {:?} at {} Hz, trained on {:?}",
        metadata.action_space,
        metadata.action_names,
        metadata.control_rate_hz,
        metadata.trained_tasks
    );
    let period = Duration::from_secs_f64(1.0 / metadata.control_rate_hz);
    client.reset()?; // a new episode
    for t in 0..steps {
        let tick = Instant::now();
        let reply = client.infer(&grab(t), None)?;
        apply(t, &reply.action, reply.timing.infer_ms);
        std::thread::sleep(period.saturating_sub(tick.elapsed()));
    }
    client.close()?;
    Ok(())
}

/// Stand-in camera: a 640×480 gradient that drifts with time.
fn grab(t: usize) -> Frame {
    let mut frame = Frame::black(640, 480);
    for y in 0..480 {
        for x in 0..640 {
            let v = ((x + 4 * t as u32) % 256) as u8;
            frame.set(x, y, [v, (y % 256) as u8, 128]);
        }
    }
    frame
}

/// Stand-in arm.
fn apply(t: usize, action: &[f32], infer_ms: f64) {
    println!("step {t:3}: action {action:?} ({infer_ms:.2} ms on the server)");
}
