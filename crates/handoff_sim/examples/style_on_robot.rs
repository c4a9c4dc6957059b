//! How often the simulated person's habits succeed when the robot's gripper carries them out:
//! the human demonstrator (style gap `gap`) acting closed-loop in the robot's body, first attempts
//! over `episodes` seeds per variant.
//!
//! `cargo run --profile dev -p handoff_sim --example style_on_robot -- <task> <gap> [episodes]`
use handoff_core::{Embodiment, Env};
use handoff_sim::{measurement_seed, Catalog, DemoStyle, Demonstrator, SimEnv, StyleGap};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [task, gap, rest @ ..] = args.as_slice() else {
        return Err("usage: style_on_robot <task> <gap> [episodes]".into());
    };
    let gap: f32 = gap
        .parse()
        .map_err(|e| format!("gap '{gap}': {e} (a number in [0, 1])"))?;
    let gap = StyleGap::new(gap).ok_or("the gap lies in [0, 1]")?;
    let episodes: u64 = match rest.first() {
        Some(s) => s
            .parse()
            .map_err(|e| format!("episodes '{s}': {e} (a whole number)"))?,
        None => 40,
    };
    let catalog = Catalog::builtin()?;
    let spec = catalog.task(task)?;
    for (salt, variant) in spec.variant_names().iter().enumerate() {
        let mut rates = Vec::new();
        for body in [Embodiment::Human, Embodiment::Robot] {
            let mut env = SimEnv::new(spec, variant, body)?;
            let mut ok = 0;
            let mut steps = 0;
            for i in 0..episodes {
                let seed = measurement_seed(salt, i);
                let mut person = Demonstrator::new(DemoStyle::Human(gap), &spec.success, seed);
                env.reset(seed)?;
                for step in 0..spec.horizon {
                    let action = person.act(&env.state());
                    if env.step(&action)?.success {
                        ok += 1;
                        steps += step + 1;
                        break;
                    }
                }
            }
            rates.push(format!(
                "{:?} hand {:>5.1} % (mean {:.1} steps)",
                body,
                100.0 * ok as f64 / episodes as f64,
                steps as f64 / ok.max(1) as f64
            ));
        }
        println!("{variant:<20} {}", rates.join(", "));
    }
    Ok(())
}
