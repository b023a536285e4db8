//! Recordings in a browser with nothing installed: Rerun's web viewer served from the
//! `vservo` binary (feature `web`).
//!
//! Rerun 0.36.3's feature `web_viewer` embeds a prebuilt web viewer (HTML, JS and a
//! ~42 MB wasm file, from the `re_web_viewer_server` crate) and a gRPC message proxy
//! (`re_grpc_server`). A [`Server`] runs both on 127.0.0.1: the proxy at
//! `rerun+http://127.0.0.1:<grpc port>/proxy` keeps every message it is given (so a
//! browser that connects late still gets everything) and the page at
//! `http://127.0.0.1:<web port>/?url=<the proxy>` connects to it. Files are replayed
//! into the proxy message by message, each with its own store and blueprint; live runs
//! (`--serve`) stream into the same proxy through [`Server::sink`].

use super::RecordError;
use std::path::{Path, PathBuf};

/// Rerun's default port of the web viewer (`rerun --serve-web`).
pub const DEFAULT_WEB_PORT: u16 = 9090;

/// Rerun's default port of the gRPC proxy.
pub const DEFAULT_GRPC_PORT: u16 = 9876;

/// Where to serve the viewer, and whether to open a browser on it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServeConfig {
    /// The HTTP port of the web viewer.
    pub web_port: u16,
    /// The port of the gRPC proxy the viewer reads from.
    pub grpc_port: u16,
    /// Open the system's browser on the viewer's URL.
    pub open_browser: bool,
}

impl Default for ServeConfig {
    fn default() -> ServeConfig {
        ServeConfig {
            web_port: DEFAULT_WEB_PORT,
            grpc_port: DEFAULT_GRPC_PORT,
            open_browser: true,
        }
    }
}

impl ServeConfig {
    /// The gRPC proxy's URL.
    pub fn proxy_url(&self) -> String {
        format!("rerun+http://127.0.0.1:{}/proxy", self.grpc_port)
    }

    /// The URL of the page: the web viewer, told where the proxy is. (The page also
    /// takes `&theme=dark`, but the 0.36.3 viewer follows the system's theme anyway.)
    pub fn viewer_url(&self) -> String {
        format!(
            "http://127.0.0.1:{}/?url={}",
            self.web_port,
            percent_encode(&self.proxy_url())
        )
    }
}

/// Percent-encode everything but ASCII letters and digits (as Rerun's own viewer URLs).
fn percent_encode(text: &str) -> String {
    text.bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect()
}

/// A one-line error for a port that cannot be used.
fn port_in_use(port: u16, what: &str, option: &str, why: &str) -> RecordError {
    RecordError::PortInUse(format!(
        "port {port} ({what}) is not free on 127.0.0.1: {why}; choose another with {option} PORT"
    ))
}

/// Check, before anything starts, that both ports can be listened on.
pub fn check_ports(config: &ServeConfig) -> Result<(), RecordError> {
    if config.web_port == config.grpc_port {
        return Err(RecordError::PortInUse(format!(
            "--web-port and --grpc-port are both {}; give them different ports",
            config.web_port
        )));
    }
    for (port, what, option) in [
        (config.web_port, "web viewer", "--web-port"),
        (config.grpc_port, "gRPC proxy", "--grpc-port"),
    ] {
        std::net::TcpListener::bind(("127.0.0.1", port))
            .map_err(|e| port_in_use(port, what, option, &e.to_string()))?;
    }
    Ok(())
}

#[cfg(feature = "web")]
mod server {
    use super::*;
    use rerun::grpc_server::GrpcServerSink;
    use rerun::log::LogMsg;
    use rerun::sink::LogSink;
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    /// The web viewer and the gRPC proxy it reads from; both stop when it is dropped
    /// (the proxy after handing on what it was given).
    pub struct Server {
        config: ServeConfig,
        proxy: Arc<GrpcServerSink>,
        /// The web viewer's HTTP server (`re_web_viewer_server::WebViewerServer`, a type
        /// the rerun crate does not re-export); dropping it stops the server.
        web: Option<Box<dyn std::any::Any + Send + Sync>>,
    }

    /// A sink that hands a recording's messages to a shared proxy: many recordings
    /// (every run of `vservo watch --serve`) stream through one server.
    struct ProxySink(Arc<GrpcServerSink>);

    impl LogSink for ProxySink {
        fn send(&self, msg: LogMsg) {
            self.0.send(msg);
        }
        fn flush_blocking(&self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
            self.0.flush_blocking(timeout)
        }
        fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
            self.0.default_batcher_config()
        }
    }

    impl Server {
        /// Start the proxy and the web viewer on 127.0.0.1 (ports checked first), and
        /// open a browser on the page when asked.
        pub fn start(config: &ServeConfig) -> Result<Server, RecordError> {
            check_ports(config)?;
            // the page first: it binds its port here and fails cleanly
            let web = rerun::serve_web_viewer(rerun::web_viewer::WebViewerConfig {
                bind_ip: "127.0.0.1".into(),
                web_port: config.web_port.into(),
                connect_to: vec![config.proxy_url()],
                open_browser: false,
                ..Default::default()
            })
            .map_err(|e| port_in_use(config.web_port, "web viewer", "--web-port", &e.to_string()))?;
            let options = rerun::ServerOptions {
                // keep everything: the files are small, and a browser that connects
                // later must still see the first run
                memory_limit: rerun::MemoryLimit::from_fraction_of_total(0.25),
                ..Default::default()
            };
            // the proxy binds its port on a thread of its own, and only logs a failure
            // there: the check above is what reports a port in use
            let proxy = GrpcServerSink::new("127.0.0.1", config.grpc_port, options)
                .map_err(|e| RecordError::PortInUse(format!("127.0.0.1:{}: {e}", config.grpc_port)))?;
            wait_until_listening(config.grpc_port)
                .map_err(|why| port_in_use(config.grpc_port, "gRPC proxy", "--grpc-port", &why))?;
            if config.open_browser {
                open_browser(&config.viewer_url());
            }
            Ok(Server {
                config: config.clone(),
                proxy: Arc::new(proxy),
                web: Some(Box::new(web)),
            })
        }

        /// What it serves.
        pub fn config(&self) -> &ServeConfig {
            &self.config
        }

        /// A sink for a recording stream that sends it through this server.
        pub fn sink(&self) -> Box<dyn LogSink> {
            Box::new(ProxySink(self.proxy.clone()))
        }

        /// Hand decoded messages to the proxy.
        pub fn send(&self, messages: Vec<LogMsg>) {
            for msg in messages {
                self.proxy.send(msg);
            }
        }
    }

    impl Drop for Server {
        fn drop(&mut self) {
            // the page first (no new browser connects), then the proxy
            drop(self.web.take());
        }
    }

    /// Wait until the proxy accepts connections (it starts on a thread of its own).
    fn wait_until_listening(port: u16) -> Result<(), String> {
        let start = Instant::now();
        let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
        loop {
            if std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
                return Ok(());
            }
            if start.elapsed() > Duration::from_secs(5) {
                return Err("the gRPC proxy did not start listening within 5 s".into());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Open the system's browser on `url` (`xdg-open`, `open` or `start`); a failure only
    /// prints a note, the URL is printed anyway.
    fn open_browser(url: &str) {
        let (program, args): (&str, Vec<&str>) = if cfg!(target_os = "macos") {
            ("open", vec![url])
        } else if cfg!(windows) {
            ("cmd", vec!["/C", "start", "", url])
        } else {
            ("xdg-open", vec![url])
        };
        let spawned = std::process::Command::new(program)
            .args(args)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn();
        if spawned.is_err() {
            eprintln!("note: could not open a browser ({program}); open the URL below yourself");
        }
    }

    /// The server of this process's `--serve` runs, started by the first of them.
    static SHARED: Mutex<Option<Arc<Server>>> = Mutex::new(None);

    /// The server for `config`: the one already running for it, or a new one.
    pub fn shared(config: &ServeConfig) -> Result<Arc<Server>, RecordError> {
        let mut shared = SHARED
            .lock()
            .map_err(|_| RecordError::Flush("the web viewer's state is poisoned".into()))?;
        if let Some(server) = shared.as_ref().filter(|s| s.config() == config) {
            return Ok(server.clone());
        }
        let server = Arc::new(Server::start(config)?);
        *shared = Some(server.clone());
        Ok(server)
    }

    /// Stop the shared server, if one runs (after the last recording has finished).
    pub fn stop_shared() {
        let server = SHARED.lock().ok().and_then(|mut s| s.take());
        drop(server);
    }

    /// Decode a recording file into its messages; one line naming the file when it
    /// is not a complete recording.
    pub fn read_messages(path: &Path) -> Result<Vec<LogMsg>, String> {
        use rerun::external::re_log_encoding::DecoderApp;
        let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut decoder = DecoderApp::decode_lazy(std::io::BufReader::new(file));
        let messages = decoder
            .by_ref()
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("{}: not a readable Rerun recording ({e})", path.display()))?;
        if messages.is_empty() {
            return Err(format!("{}: an empty recording", path.display()));
        }
        super::super::content::check_footer(&decoder).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(messages)
    }
}

#[cfg(feature = "web")]
pub use server::{read_messages, shared, stop_shared, Server};

/// Without feature `web` no server ever runs: nothing to stop.
#[cfg(not(feature = "web"))]
pub fn stop_shared() {}

/// The recordings `vservo report` wrote into `dir` (from its `report.json`): the one
/// it lists first for Figure 11 (Figures 11–16 as the paper draws them, the arm in
/// view), then the others in report order.
pub fn report_recordings(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let index = dir.join("report.json");
    let text = std::fs::read_to_string(&index).map_err(|e| {
        format!(
            "{}: {e} (run `vservo report` first, run from the repository's folder, or name .rrd files)",
            index.display()
        )
    })?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", index.display()))?;
    let runs = report["runs"]
        .as_array()
        .ok_or_else(|| format!("{}: runs: expected a list of runs", index.display()))?;
    let mut files: Vec<PathBuf> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| {
            run["recording"]
                .as_str()
                .map(|r| dir.join(r))
                .ok_or_else(|| format!("{}: runs[{i}].recording: expected a file name", index.display()))
        })
        .collect::<Result<_, _>>()?;
    let figure_11 = report["figures"]
        .as_array()
        .and_then(|f| f.iter().find(|f| f["figure"] == 11))
        .and_then(|f| f["recording"].as_str())
        .map(|r| dir.join(r));
    if let Some(pos) = figure_11.and_then(|f| files.iter().position(|p| *p == f)) {
        let first = files.remove(pos);
        files.insert(0, first);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_viewer_url_carries_the_proxy_percent_encoded() {
        let config = ServeConfig {
            web_port: 9191,
            grpc_port: 9877,
            open_browser: false,
        };
        assert_eq!(config.proxy_url(), "rerun+http://127.0.0.1:9877/proxy");
        assert_eq!(
            config.viewer_url(),
            "http://127.0.0.1:9191/?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A9877%2Fproxy"
        );
    }

    #[test]
    fn a_port_in_use_is_one_line_naming_the_port_and_the_option() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = taken.local_addr().unwrap().port();
        let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let free_port = free.local_addr().unwrap().port();
        drop(free);
        let config = ServeConfig {
            web_port: free_port,
            grpc_port: port,
            open_browser: false,
        };
        let err = check_ports(&config).unwrap_err().to_string();
        assert!(
            err.contains(&format!("port {port}")) && err.contains("--grpc-port"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1);
        let same = ServeConfig {
            web_port: port,
            grpc_port: port,
            open_browser: false,
        };
        assert!(check_ports(&same).unwrap_err().to_string().contains("different ports"));
    }

    #[test]
    fn the_report_index_lists_its_recordings_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let err = report_recordings(dir.path()).unwrap_err();
        assert!(err.contains("report.json") && err.contains("vservo report"), "{err}");
        std::fs::write(
            dir.path().join("report.json"),
            r#"{"runs": [{"recording": "b.rrd"}, {"recording": "a.rrd"}, {"recording": "c.rrd"}]}"#,
        )
        .unwrap();
        let [a, b, c] = ["a.rrd", "b.rrd", "c.rrd"].map(|f| dir.path().join(f));
        assert_eq!(
            report_recordings(dir.path()).unwrap(),
            [b.clone(), a.clone(), c.clone()]
        );
        // the recording of Figure 11 first
        std::fs::write(
            dir.path().join("report.json"),
            r#"{"figures": [{"figure": 5, "recording": "b.rrd"}, {"figure": 11, "recording": "c.rrd"}],
                "runs": [{"recording": "b.rrd"}, {"recording": "a.rrd"}, {"recording": "c.rrd"}]}"#,
        )
        .unwrap();
        assert_eq!(report_recordings(dir.path()).unwrap(), [c, b, a]);
        std::fs::write(dir.path().join("report.json"), r#"{"runs": [{"recording": 3}]}"#).unwrap();
        assert!(report_recordings(dir.path()).unwrap_err().contains("runs[0].recording"));
    }
}
