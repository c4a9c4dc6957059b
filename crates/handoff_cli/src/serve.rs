//! `handoff serve`: serve a trained BC policy to a robot over the OpenPI websocket protocol.
use anyhow::{bail, Context, Result};
use handoff_serve::{ApiKey, BackgroundServer, BatchConfig, ServeConfig};
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `handoff serve`.
#[derive(clap::Args)]
pub struct Args {
    /// The BC run folder (from `handoff train-bc`).
    #[arg(long)]
    policy: PathBuf,
    /// The address to listen on; anything but a loopback address exposes the policy to the
    /// network (use --api-key-file then).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The port (0 picks a free one).
    #[arg(long, default_value_t = 8000)]
    port: u16,
    /// A file holding the API key clients must send (`Authorization: Api-Key <key>`).
    #[arg(long)]
    api_key_file: Option<PathBuf>,
    /// The largest batch of concurrent requests run in one forward pass.
    #[arg(long, default_value_t = 8)]
    max_batch: usize,
    /// How long (ms) the first request of a batch waits for others.
    #[arg(long, default_value_t = 2.0)]
    max_wait_ms: f64,
    /// The largest message accepted, in MiB.
    #[arg(long, default_value_t = 8)]
    max_message_mib: usize,
    /// Open connections at most.
    #[arg(long, default_value_t = 64)]
    max_connections: usize,
    /// Start the server, check it against the policy (health, metadata, actions, resizing,
    /// reset, a refused message), print the result and stop.
    #[arg(long)]
    check: bool,
}

/// Serves until SIGINT/SIGTERM, or runs the self-check.
pub fn run(args: Args) -> Result<()> {
    let config = config(&args)?;
    if args.check {
        return check(&args, config);
    }
    let policy = args.policy.display().to_string();
    let report = handoff_serve::serve(&args.policy, config, |server| match server.local_addr() {
        Ok(addr) => eprintln!("serving {policy} on ws://{addr} (GET /healthz; Ctrl-C stops)"),
        Err(e) => eprintln!("serving {policy}: {e}"),
    })
    .with_context(|| format!("serving {}", args.policy.display()))?;
    eprintln!(
        "stopped: {} connections, {} requests answered, {} messages and {} connections refused",
        report.connections, report.requests, report.refused_messages, report.refused_handshakes
    );
    Ok(())
}

fn config(args: &Args) -> Result<ServeConfig> {
    let addr = address(&args.host, args.port)?;
    if !(args.max_wait_ms.is_finite() && args.max_wait_ms >= 0.0) {
        bail!("--max-wait-ms {} is not a duration", args.max_wait_ms);
    }
    let mut config = ServeConfig::new(addr, f64::from(handoff_sim::CONTROL_HZ));
    config.batching = BatchConfig {
        max_batch: args.max_batch,
        max_wait: Duration::from_secs_f64(args.max_wait_ms / 1e3),
    };
    config.max_message_bytes = args.max_message_mib.saturating_mul(1 << 20);
    config.max_connections = args.max_connections;
    config.log = true;
    if let Some(path) = &args.api_key_file {
        config.api_key = Some(ApiKey::from_file(path)?);
    }
    if !addr.ip().is_loopback() && config.api_key.is_none() {
        eprintln!("warning: listening on {addr} without --api-key-file: anyone who can reach it can drive the policy");
    }
    Ok(config.validated()?)
}

fn address(host: &str, port: u16) -> Result<SocketAddr> {
    (host, port)
        .to_socket_addrs()
        .with_context(|| format!("resolving --host {host}"))?
        .next()
        .with_context(|| format!("--host {host} resolves to no address"))
}

fn check(args: &Args, mut config: ServeConfig) -> Result<()> {
    config.log = false;
    let key = config.api_key.as_ref().map(|k| k.expose().to_string());
    let server = BackgroundServer::start(&args.policy, config)
        .with_context(|| format!("starting the server for {}", args.policy.display()))?;
    let addr = server.addr().to_string();
    let lines = handoff_serve::check(&args.policy, &addr, key.as_deref());
    let report = server.stop()?;
    for line in
        lines.with_context(|| format!("checking the server for {}", args.policy.display()))?
    {
        println!("ok  {line}");
    }
    println!("check passed ({} requests answered)", report.requests);
    Ok(())
}
