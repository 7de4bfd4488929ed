//! zenoh-bridge-ros2dds for langnav: the `ros2dds` plugin of the zenoh-plugin-ros2dds crate,
//! linked statically into a Zenoh runtime (router mode unless the configuration says otherwise).
//!
//! The flags follow upstream's zenoh-bridge-ros2dds where they overlap (-c, -l, -e, -m, -n, -d,
//! --rest-http-port), plus zenohd's `--cfg KEY:VALUE`; each overrides the configuration file. As
//! upstream, the REST plugin is linked in and runs when configured (`--rest-http-port` or
//! `plugins/rest`). As upstream does, the
//! bridge always timestamps publications (the publication cache of TRANSIENT_LOCAL topics needs
//! them) and serves its admin space (`@/<id>/ros2/**`).

use std::process::ExitCode;

use clap::Parser;
use serde_json::json;
use zenoh::{
    config::{Config, WhatAmI},
    internal::{plugins::PluginsManager, runtime::RuntimeBuilder},
};
use zenoh_config::ModeDependentValue;
use zenoh_plugin_trait::Plugin;

#[derive(Parser, Debug)]
#[command(version, about = "zenoh-bridge-ros2dds for langnav: the ros2dds plugin in a Zenoh runtime")]
struct Args {
    /// Zenoh configuration file (JSON5 or YAML), e.g. deploy/bridge/bridge.json5.
    #[arg(short, long, value_name = "PATH")]
    config: Option<String>,
    /// Zenoh mode: router (the default), peer or client.
    #[arg(short, long, value_parser = ["router", "peer", "client"])]
    mode: Option<String>,
    /// Endpoint to listen on (repeatable; replaces the configured ones).
    #[arg(short, long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Endpoint to connect to (repeatable; replaces the configured ones).
    #[arg(short = 'e', long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// ROS namespace put in front of every routed name (`/bot1`: /tf is routed as bot1/tf).
    #[arg(short, long)]
    namespace: Option<String>,
    /// DDS domain of the ROS 2 side.
    #[arg(short, long, env = "ROS_DOMAIN_ID")]
    domain: Option<u32>,
    /// Serve the admin space over HTTP on this port or address (the REST plugin), e.g.
    /// `127.0.0.1:8002`.
    #[arg(long, value_name = "PORT | IP:PORT")]
    rest_http_port: Option<String>,
    /// Any other configuration value as KEY:JSON5 (repeatable),
    /// e.g. `plugins/ros2dds/ros_localhost_only:true`.
    #[arg(long, value_name = "KEY:VALUE")]
    cfg: Vec<String>,
}

fn insert(config: &mut Config, key: &str, value: serde_json::Value) -> Result<(), String> {
    config
        .insert_json5(key, &value.to_string())
        .map_err(|e| format!("invalid {key}: {e}"))
}

fn build_config(args: &Args) -> Result<Config, String> {
    let mut config = match &args.config {
        Some(path) => Config::from_file(path).map_err(|e| format!("cannot load {path}: {e}"))?,
        None => Config::default(),
    };
    if let Some(mode) = &args.mode {
        insert(&mut config, "mode", json!(mode))?;
    } else if config.mode().is_none() {
        config.set_mode(Some(WhatAmI::Router)).map_err(|_| "invalid mode".to_string())?;
    }
    if !args.listen.is_empty() {
        insert(&mut config, "listen/endpoints", json!(args.listen))?;
    }
    if !args.connect.is_empty() {
        insert(&mut config, "connect/endpoints", json!(args.connect))?;
    }
    if let Some(namespace) = &args.namespace {
        insert(&mut config, "plugins/ros2dds/namespace", json!(namespace))?;
    }
    if let Some(domain) = args.domain {
        insert(&mut config, "plugins/ros2dds/domain", json!(domain))?;
    }
    if let Some(port) = &args.rest_http_port {
        insert(&mut config, "plugins/rest/http_port", json!(port))?;
    }
    for item in &args.cfg {
        let (key, value) = item
            .split_once(':')
            .ok_or_else(|| format!("--cfg {item:?}: expected KEY:VALUE"))?;
        config
            .insert_json5(key, value)
            .map_err(|e| format!("--cfg {item:?}: {e}"))?;
    }
    config
        .timestamping
        .set_enabled(Some(ModeDependentValue::Unique(true)))
        .map_err(|_| "cannot enable timestamping".to_string())?;
    config
        .adminspace
        .set_enabled(true)
        .map_err(|_| "cannot enable the admin space".to_string())?;
    config
        .plugins_loading
        .set_enabled(true)
        .map_err(|_| "cannot enable plugins".to_string())?;
    Ok(config)
}

async fn stop_signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .expect("SIGTERM handler");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {},
        _ = term.recv() => {},
    }
}

#[tokio::main]
async fn main() -> ExitCode {
    zenoh::init_log_from_env_or("info");
    let args = Args::parse();
    let config = match build_config(&args) {
        Ok(config) => config,
        Err(e) => {
            eprintln!("langnav-bridge-ros2dds: {e}");
            return ExitCode::from(2);
        }
    };
    tracing::info!(
        "langnav-bridge-ros2dds with zenoh-plugin-ros2dds {}",
        zenoh_plugin_ros2dds::ROS2Plugin::PLUGIN_LONG_VERSION
    );

    let mut plugins = PluginsManager::static_plugins_only();
    if config.plugin("rest").is_some() {
        plugins.declare_static_plugin::<zenoh_plugin_rest::RestPlugin, &str>("rest", true);
    }
    plugins.declare_static_plugin::<zenoh_plugin_ros2dds::ROS2Plugin, &str>("ros2dds", true);
    let mut runtime = match RuntimeBuilder::new(config)
        .plugins_manager(plugins)
        .build()
        .await
    {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("langnav-bridge-ros2dds: cannot build the Zenoh runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = runtime.start().await {
        eprintln!("langnav-bridge-ros2dds: cannot start the Zenoh runtime: {e}");
        return ExitCode::FAILURE;
    }
    stop_signal().await;
    tracing::info!("langnav-bridge-ros2dds stopping");
    ExitCode::SUCCESS
}
