//! `stereopolicy serve`: a trained policy behind the openpi websocket protocol.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use sp_diffusion::SchedulerConfig;
use sp_serve::{ObservationMapping, ServerConfig};
use sp_sim::scene::{EXTERNAL_VIEW, WRIST_VIEW};

#[derive(clap::Args, Debug, Clone)]
pub struct ServeArgs {
    /// A checkpoint folder written by `train` (or `demo`: out/demo/stereo/checkpoint).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Interface to bind; the default accepts local clients only.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Require `Authorization: Api-Key <KEY>` from every client. A flag shows in `ps`: prefer
    /// `--api-key-file` or the STEREOPOLICY_API_KEY variable. Plain ws sends the key in clear;
    /// off loopback, put the server behind a TLS-terminating proxy (wss).
    #[arg(long, conflicts_with = "api_key_file")]
    pub api_key: Option<String>,
    /// Read the API key from this file (its first line).
    #[arg(long)]
    pub api_key_file: Option<PathBuf>,
    /// Denoising: `ddim-N` (N steps) or `ddpm` (the 100 training steps); by default ddim-16, or
    /// an imported policy's own sampler.
    #[arg(long, value_parser = crate::args::scheduler)]
    pub scheduler: Option<SchedulerConfig>,
    /// Camera view names in the policy's view order; requests send
    /// `observation.images.<name>_left` / `_right` (or a side-by-side `observation.images.<name>`).
    /// By default `front,wrist`, or an imported policy's own camera keys (imported.json).
    #[arg(long, value_delimiter = ',')]
    pub cameras: Option<Vec<String>>,
    /// Largest message accepted, in MiB.
    #[arg(long, default_value_t = 32)]
    pub max_message_mib: usize,
    /// Seeds the sampling noise of requests that carry no `seed`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Connections served at once; more are refused with a 503 naming the limit.
    #[arg(long, default_value_t = sp_serve::server::DEFAULT_MAX_CONNECTIONS)]
    pub max_connections: usize,
    /// The most memory all connections' partly received messages may hold together, in MiB
    /// (at least --max-connections x --max-message-mib).
    #[arg(long, default_value_t = ServerConfig::default().memory_budget_bytes >> 20)]
    pub memory_budget_mib: usize,
    /// Seconds a new connection has to finish its websocket handshake.
    #[arg(long, default_value_t = ServerConfig::default().handshake_timeout.as_secs())]
    pub handshake_timeout_secs: u64,
    /// A connection that sends nothing for this many seconds is closed.
    #[arg(long, default_value_t = ServerConfig::default().idle_timeout.as_secs())]
    pub idle_timeout_secs: u64,
    /// Requests that queue while the model is busy are answered by one batched inference of at
    /// most this many (each with its own noise and history); 1 answers them one at a time.
    #[arg(long, default_value_t = ServerConfig::default().workers.max_batch, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub max_batch: usize,
    /// Inference threads sharing the policy (each answers its own requests or batch) [default:
    /// one per core].
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub inference_workers: Option<usize>,
}

/// The environment variable an API key may come from.
const API_KEY_VARIABLE: &str = "STEREOPOLICY_API_KEY";

/// The API key: the flag's, the file's first line, or the environment variable's.
fn api_key(args: &ServeArgs) -> anyhow::Result<Option<String>> {
    if let Some(key) = &args.api_key {
        return Ok(Some(key.clone()));
    }
    if let Some(path) = &args.api_key_file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the API key from {}", path.display()))?;
        let key = text.lines().next().unwrap_or_default().trim().to_string();
        if key.is_empty() {
            anyhow::bail!("{}: the API key file is empty", path.display());
        }
        return Ok(Some(key));
    }
    Ok(std::env::var(API_KEY_VARIABLE).ok().filter(|k| !k.is_empty()))
}

/// The policy's camera names: the flag's, or an imported policy's own keys, or the views of the
/// checkpoint's stereo mapping (in the policy's order), or `front,wrist`. An imported policy's
/// cameras must come in its order: swapped, each image would reach the other camera's network.
fn cameras(args: &ServeArgs, training_cameras: &sp_data::StereoMapping) -> anyhow::Result<Vec<String>> {
    let imported = sp_import::Provenance::read(&args.checkpoint)?;
    match (&args.cameras, imported) {
        (Some(given), Some(imported))
            if given[..given.len().min(imported.cameras.len())] != imported.cameras[..] =>
        {
            anyhow::bail!(
                "--cameras {} does not match the imported policy's cameras, in its order: {} (imported.json)",
                given.join(","),
                imported.cameras.join(",")
            )
        }
        (Some(given), _) => Ok(given.clone()),
        (None, Some(imported)) => Ok(imported.cameras),
        (None, None) if !training_cameras.is_empty() => Ok(training_cameras.0.keys().cloned().collect()),
        (None, None) => Ok(vec![EXTERNAL_VIEW.to_string(), WRIST_VIEW.to_string()]),
    }
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let api_key = api_key(&args)?;
    let policy = crate::eval::load_for_inference(&args.checkpoint, args.scheduler.as_ref())?;
    let sampler = policy.config().scheduler.label();
    let training_cameras = crate::camera_record::read(&args.checkpoint)?;
    let cameras = cameras(&args, &training_cameras)?;
    let mapping = ObservationMapping {
        training_cameras,
        ..ObservationMapping::for_policy(&policy, &cameras)?
    };
    let config = ServerConfig {
        host: args.host.clone(),
        port: args.port,
        api_key: api_key.clone(),
        max_message_bytes: args.max_message_mib << 20,
        seed: args.seed,
        max_connections: args.max_connections,
        memory_budget_bytes: args.memory_budget_mib << 20,
        handshake_timeout: std::time::Duration::from_secs(args.handshake_timeout_secs),
        idle_timeout: std::time::Duration::from_secs(args.idle_timeout_secs),
        workers: sp_serve::inference::Workers {
            threads: args
                .inference_workers
                .unwrap_or_else(sp_serve::inference::default_workers),
            max_batch: args.max_batch,
        },
    };
    let variant = policy.variant();
    let server = sp_serve::spawn(policy, mapping.clone(), config)?;
    // A closed stdout (`serve | head -1`, a log pipe that went away) must not take the server
    // down with a panic in `println!`: the banner is written and its errors ignored.
    let mut stdout = std::io::stdout();
    let _ = writeln!(
        stdout,
        "serving the {} policy of {} ({}) on ws://{addr} (health: http://{addr}/healthz){}",
        crate::args::kebab_name(&variant),
        args.checkpoint.display(),
        sampler,
        if api_key.is_some() {
            ", API key required"
        } else {
            ""
        },
        addr = server.addr,
    );
    let _ = writeln!(stdout, "request keys: {}", mapping.expected_keys().join(", "));
    let _ = stdout.flush();
    server.wait();
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, FromArgMatches};

    use super::*;

    fn serve_args(flags: &[&str]) -> ServeArgs {
        let argv = ["stereopolicy", "serve", "--checkpoint", "c"]
            .into_iter()
            .chain(flags.iter().copied());
        let matches = crate::Cli::command().try_get_matches_from(argv).unwrap();
        match crate::Cli::from_arg_matches(&matches).unwrap().command {
            crate::Command::Serve(args) => args,
            _ => unreachable!("parsed a serve command"),
        }
    }

    #[test]
    fn the_api_key_comes_from_the_flag_or_a_file_and_an_empty_file_is_refused() {
        assert_eq!(
            api_key(&serve_args(&["--api-key", "k1"])).unwrap().as_deref(),
            Some("k1")
        );
        let file = std::env::temp_dir().join(format!("sp-api-key-{}", std::process::id()));
        std::fs::write(&file, "  s3cret \nignored\n").unwrap();
        let from_file = api_key(&serve_args(&["--api-key-file", file.to_str().unwrap()])).unwrap();
        assert_eq!(from_file.as_deref(), Some("s3cret"));
        std::fs::write(&file, "\n").unwrap();
        let err = api_key(&serve_args(&["--api-key-file", file.to_str().unwrap()])).unwrap_err();
        assert!(err.to_string().contains("empty"), "{err}");
        let _ = std::fs::remove_file(&file);
        assert!(
            crate::Cli::command()
                .try_get_matches_from([
                    "stereopolicy",
                    "serve",
                    "--checkpoint",
                    "c",
                    "--api-key",
                    "a",
                    "--api-key-file",
                    "f"
                ])
                .is_err()
        );
    }
}
