//! Viewing in a browser with nothing installed, end to end with the built binary and
//! no display: `vservo view` serves Rerun's web viewer (the page and its wasm) and the
//! recordings through the gRPC proxy the viewer reads, read here the way the browser
//! reads them (gRPC-web over HTTP/1.1); `run --serve` and `watch --serve` stream live
//! into the same proxy; ports in use and bad files are one line and exit code 2;
//! Ctrl-C stops the server cleanly.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vservo::record::view::read_messages;

const BIN: &str = env!("CARGO_BIN_EXE_vservo");

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A port nothing listens on (the OS's pick, released).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A running `vservo`, its stdout lines gathered as they come.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
    stdout: Vec<String>,
}

impl Running {
    fn start(args: &[&str]) -> Running {
        let mut child = Command::new(BIN)
            .args(args)
            .current_dir(manifest_dir())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let (tx, lines) = mpsc::channel();
        let out = BufReader::new(child.stdout.take().unwrap());
        std::thread::spawn(move || out.lines().map_while(Result::ok).for_each(|l| drop(tx.send(l))));
        Running {
            child,
            lines,
            stdout: Vec::new(),
        }
    }

    /// Wait for a line of stdout that contains `text`.
    fn wait_for(&mut self, text: &str, limit: Duration) -> String {
        let start = Instant::now();
        loop {
            if let Some(l) = self.stdout.iter().find(|l| l.contains(text)) {
                return l.clone();
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!("no line with `{text}` within {limit:?}:\n{}", self.stdout.join("\n"));
            }
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(50)) {
                self.stdout.push(l);
            }
        }
    }

    fn interrupt(&self) {
        let status = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }

    /// Wait for the process to end; its exit code.
    fn exit_code(&mut self, limit: Duration) -> i32 {
        let start = Instant::now();
        loop {
            while let Ok(l) = self.lines.try_recv() {
                self.stdout.push(l);
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(100));
                while let Ok(l) = self.lines.try_recv() {
                    self.stdout.push(l);
                }
                return status.code().unwrap_or(-1);
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!("still running after {limit:?}:\n{}", self.stdout.join("\n"));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An HTTP response: status, headers (lower-case names), body.
type Response = (u16, Vec<(String, String)>, Vec<u8>);

/// Read an HTTP/1.1 response to EOF: status, headers (lower-case names) and the body,
/// de-chunked.
fn read_response(stream: &mut TcpStream) -> Response {
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).unwrap();
    parse_response(&raw).expect("a whole HTTP response")
}

/// Split a response into status, headers and (de-chunked) body; `None` while the
/// head is incomplete. A chunked body may be cut short: what arrived is returned.
fn parse_response(raw: &[u8]) -> Option<Response> {
    let end = raw.windows(4).position(|w| w == b"\r\n\r\n")?;
    let head = String::from_utf8_lossy(&raw[..end]).into_owned();
    let mut lines = head.lines();
    let status: u16 = lines.next()?.split_whitespace().nth(1)?.parse().ok()?;
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let mut body = &raw[end + 4..];
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    if !chunked {
        return Some((status, headers, body.to_vec()));
    }
    let mut out = Vec::new();
    while let Some(line_end) = body.windows(2).position(|w| w == b"\r\n") {
        let size_text = String::from_utf8_lossy(&body[..line_end]).into_owned();
        let Ok(size) = usize::from_str_radix(size_text.split(';').next().unwrap_or("").trim(), 16) else {
            break;
        };
        let data = &body[line_end + 2..];
        if size == 0 {
            break;
        }
        let take = size.min(data.len());
        out.extend_from_slice(&data[..take]);
        if take < size || data.len() < size + 2 {
            break;
        }
        body = &data[size + 2..];
    }
    Some((status, headers, out))
}

fn http_get(port: u16, path: &str) -> Response {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    read_response(&mut stream)
}

/// How many messages of each kind: (store infos, Arrow chunks, blueprint activations).
type Counts = (usize, usize, usize);

/// The messages a recording file holds, by kind, counted from the file's framing
/// without Rerun's decoder (the server loads files with `record::view::read_messages`,
/// which uses it; a message it lost would go unnoticed if the count came from it too).
/// An `.rrd` of Rerun 0.36 (`re_log_encoding::rrd::frames`) is one or more streams, each
/// a 12-byte header (`RRF2`, the writer's version, 4 bytes of options), then messages,
/// each a 16-byte header (kind and payload length, little-endian u64: 0 end, 1 store
/// info, 2 Arrow chunk, 3 blueprint activation) and its payload; the end message's
/// payload is the footer, followed by a 32-byte stream footer ending in `RRF2FOOT` and
/// its entry count, 1. The count is checked against `read_messages`'s too.
fn file_counts(path: &Path) -> Counts {
    let bytes = std::fs::read(path).unwrap();
    let name = path.display();
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let mut counts = (0, 0, 0);
    let mut at = 0;
    let mut streams = 0;
    while at < bytes.len() {
        assert_eq!(&bytes[at..at + 4], b"RRF2", "{name}: a stream header at byte {at}");
        streams += 1;
        at += 12;
        loop {
            assert!(at + 16 <= bytes.len(), "{name}: a message header at byte {at}");
            let (kind, len) = (u64_at(at), u64_at(at + 8) as usize);
            at += 16 + len;
            assert!(at <= bytes.len(), "{name}: a message of {len} bytes past the end");
            match kind {
                0 => break,
                1 => counts.0 += 1,
                2 => counts.1 += 1,
                3 => counts.2 += 1,
                other => panic!("{name}: a message of unknown kind {other}"),
            }
        }
        let footer = &bytes[at..at + 32];
        assert_eq!(&footer[20..28], b"RRF2FOOT", "{name}: the stream footer");
        assert_eq!(u32::from_le_bytes(footer[28..32].try_into().unwrap()), 1, "{name}");
        at += 32;
    }
    assert!(streams >= 1, "{name}: no stream");
    let mut decoded = (0, 0, 0);
    for msg in read_messages(path).unwrap() {
        match msg {
            rerun::log::LogMsg::SetStoreInfo(_) => decoded.0 += 1,
            rerun::log::LogMsg::ArrowMsg(..) => decoded.1 += 1,
            rerun::log::LogMsg::BlueprintActivationCommand(_) => decoded.2 += 1,
        }
    }
    assert_eq!(
        decoded, counts,
        "{name}: the messages the server loads, against the file's frames"
    );
    counts
}

/// Read a protobuf varint at `*at`.
fn varint(bytes: &[u8], at: &mut usize) -> Option<u64> {
    let mut value = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*at)?;
        *at += 1;
        value |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Some(value);
        }
    }
    None
}

/// What a viewer receives from the proxy at `grpc_port` within `limit`, read as the web
/// viewer reads it: the `ReadMessages` stream of `rerun.sdk_comms.v1alpha1.
/// MessageProxyService`, over gRPC-web. Each frame is a `ReadMessagesResponse` whose
/// field 1 is a `LogMsg`, whose one field says its kind (1 store info, 2 Arrow chunk,
/// 3 blueprint activation). Returns the counts and the raw messages' bytes once `done`
/// holds for the counts (or at the limit).
fn receive(grpc_port: u16, limit: Duration, done: impl Fn(Counts) -> bool) -> (Counts, Vec<u8>) {
    let mut stream = TcpStream::connect(("127.0.0.1", grpc_port)).unwrap();
    stream.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let request_body = [0u8; 5]; // an uncompressed frame holding an empty ReadMessagesRequest
    write!(
        stream,
        "POST /rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages HTTP/1.1\r\n\
         Host: 127.0.0.1:{grpc_port}\r\nContent-Type: application/grpc-web+proto\r\nX-Grpc-Web: 1\r\n\
         Accept: application/grpc-web+proto\r\nContent-Length: {}\r\n\r\n",
        request_body.len()
    )
    .unwrap();
    stream.write_all(&request_body).unwrap();
    let start = Instant::now();
    let mut raw = Vec::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut counts = (0, 0, 0);
    let mut payload = Vec::new();
    while start.elapsed() < limit {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => panic!("reading the gRPC-web stream: {e}"),
        }
        let Some((status, headers, body)) = parse_response(&raw) else {
            continue;
        };
        assert_eq!(status, 200, "{headers:?}");
        counts = (0, 0, 0);
        payload.clear();
        let mut at = 0;
        while at + 5 <= body.len() {
            let flag = body[at];
            let len = u32::from_be_bytes([body[at + 1], body[at + 2], body[at + 3], body[at + 4]]) as usize;
            if at + 5 + len > body.len() {
                break;
            }
            let frame = &body[at + 5..at + 5 + len];
            at += 5 + len;
            if flag & 0x80 != 0 {
                continue; // trailers
            }
            // ReadMessagesResponse { log_msg (1): LogMsg { msg: oneof (1 | 2 | 3) } }
            let mut i = 0;
            assert_eq!(varint(frame, &mut i), Some((1 << 3) | 2), "a ReadMessagesResponse");
            let inner_len = varint(frame, &mut i).unwrap() as usize;
            let inner = &frame[i..i + inner_len];
            let mut j = 0;
            match varint(inner, &mut j).map(|tag| tag >> 3) {
                Some(1) => counts.0 += 1,
                Some(2) => counts.1 += 1,
                Some(3) => counts.2 += 1,
                other => panic!("a LogMsg of unknown kind {other:?}"),
            }
            payload.extend_from_slice(inner);
        }
        if done(counts) {
            break;
        }
    }
    (counts, payload)
}

fn contains(haystack: &[u8], needle: &str) -> bool {
    haystack.windows(needle.len()).any(|w| w == needle.as_bytes())
}

/// A short pose-estimation recording written by the binary.
fn small_recording(dir: &Path) -> PathBuf {
    let mut s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(manifest_dir().join("scenarios/paper_pose_estimation.json")).unwrap(),
    )
    .unwrap();
    s["name"] = "small_view".into();
    s["estimators"] = serde_json::json!(["posit", "epnp"]);
    s["pose_estimation"]["duration"] = 0.4.into();
    let scenario = dir.join("small_view.json");
    std::fs::write(&scenario, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    let out = dir.join("small_view.rrd");
    let status = Command::new(BIN)
        .args(["run", scenario.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
        .status()
        .unwrap();
    assert!(status.success());
    out
}

const START: Duration = Duration::from_secs(60);

#[test]
fn view_serves_the_page_the_wasm_and_the_recording_until_ctrl_c() {
    let dir = tempfile::tempdir().unwrap();
    let file = small_recording(dir.path());
    let (web, grpc) = (free_port(), free_port());
    let (web_s, grpc_s) = (web.to_string(), grpc.to_string());
    let mut view = Running::start(&[
        "view",
        file.to_str().unwrap(),
        "--no-open",
        "--web-port",
        &web_s,
        "--grpc-port",
        &grpc_s,
    ]);
    let url_line = view.wait_for("http://127.0.0.1:", START);
    assert!(
        url_line.contains(&format!(
            "http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A{grpc}%2Fproxy"
        )),
        "{url_line}"
    );

    // the page, and the wasm viewer it loads, from the binary
    let (status, _, page) = http_get(web, "/");
    assert_eq!(status, 200);
    let page = String::from_utf8_lossy(&page);
    assert!(page.contains("re_viewer"), "the page loads the viewer: {page:.300}");
    let (status, headers, wasm) = http_get(web, "/re_viewer_bg.wasm");
    assert_eq!(status, 200);
    assert!(wasm.starts_with(b"\0asm"), "a WebAssembly module");
    let announced: usize = headers
        .iter()
        .find(|(k, _)| k == "rerun-final-length")
        .map(|(_, v)| v.parse().unwrap())
        .unwrap_or(wasm.len());
    assert_eq!(wasm.len(), announced, "the whole wasm file");
    assert!(wasm.len() > 10_000_000, "{} bytes", wasm.len());
    eprintln!("page {} bytes, wasm {} bytes", page.len(), wasm.len());

    // the recording, as the viewer receives it: every message of the file
    let expected = file_counts(&file);
    // the recording's store info, the blueprint's (twice: Rerun's SDK sends it when the
    // blueprint stream opens and again with the blueprint), its chunks, one activation
    assert!(expected.0 >= 2 && expected.1 > 10 && expected.2 == 1, "{expected:?}");
    let (got, payload) = receive(grpc, Duration::from_secs(30), |c| c == expected);
    assert_eq!(got, expected, "store infos, chunks and blueprint activations received");
    assert!(
        contains(&payload, "vservo-small_view"),
        "the recording's application id"
    );

    // a second viewer connecting later gets everything too
    let (again, _) = receive(grpc, Duration::from_secs(30), |c| c == expected);
    assert_eq!(again, expected);

    view.interrupt();
    assert_eq!(view.exit_code(Duration::from_secs(10)), 0, "{:?}", view.stdout);
    assert!(view.stdout.iter().any(|l| l == "stopped serving"), "{:?}", view.stdout);
    // the ports are free again
    TcpListener::bind(("127.0.0.1", web)).expect("the web port was released");
    TcpListener::bind(("127.0.0.1", grpc)).expect("the gRPC port was released");
}

#[test]
fn view_without_files_serves_every_recording_of_the_report() {
    let recordings = manifest_dir().join("recordings");
    let files: Vec<PathBuf> = vservo::record::view::report_recordings(&recordings).unwrap();
    assert!(files.len() >= 5, "{files:?}");
    let expected = files
        .iter()
        .map(|f| file_counts(f))
        .fold((0, 0, 0), |a, c| (a.0 + c.0, a.1 + c.1, a.2 + c.2));
    let (web, grpc) = (free_port().to_string(), free_port().to_string());
    let mut view = Running::start(&["view", "--no-open", "--web-port", &web, "--grpc-port", &grpc]);
    let line = view.wait_for("serving ", START);
    assert!(line.contains(&format!("serving {} recordings", files.len())), "{line}");
    let (got, payload) = receive(grpc.parse().unwrap(), Duration::from_secs(60), |c| c == expected);
    assert_eq!(got, expected);
    // each recording under an application id of its own: one layout each
    for f in &files {
        let name = f.file_stem().unwrap().to_str().unwrap();
        assert!(contains(&payload, &format!("vservo-{name}")), "{name}");
    }
    view.interrupt();
    assert_eq!(view.exit_code(Duration::from_secs(10)), 0);
}

/// Run `vservo` to its end (failing the test after 60 s); exit code and stderr.
fn run(args: &[&str]) -> (i32, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .current_dir(manifest_dir())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("`vservo {}` did not end", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status.code().unwrap_or(-1), err)
}

#[test]
fn a_port_in_use_is_one_line_and_exit_code_2() {
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let free = free_port().to_string();
    let file = "recordings/paper_pbvs_epnp.rrd";
    for (args, option) in [
        (
            vec!["view", file, "--no-open", "--web-port", &port, "--grpc-port", &free],
            "--web-port",
        ),
        (
            vec!["view", file, "--no-open", "--web-port", &free, "--grpc-port", &port],
            "--grpc-port",
        ),
        (
            vec![
                "run",
                "scenarios/paper_pbvs_epnp.json",
                "--serve",
                "--no-open",
                "--web-port",
                &free,
                "--grpc-port",
                &port,
            ],
            "--grpc-port",
        ),
        (
            vec![
                "watch",
                "scenarios/paper_pbvs_epnp.json",
                "--serve",
                "--no-open",
                "--web-port",
                &port,
                "--grpc-port",
                &free,
            ],
            "--web-port",
        ),
    ] {
        let (code, err) = run(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: one line: {err}");
        assert!(
            err.starts_with("error: ") && err.contains(&port) && err.contains(option),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn a_file_that_is_not_a_recording_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("notes.rrd");
    std::fs::write(&bad, "not a recording").unwrap();
    let missing = dir.path().join("missing.rrd");
    // a recording cut short (a run killed while writing it)
    let cut = dir.path().join("cut.rrd");
    let whole = std::fs::read(manifest_dir().join("recordings/paper_pbvs_epnp.rrd")).unwrap();
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    for file in [&bad, &missing, &cut] {
        let (code, err) = run(&["view", file.to_str().unwrap(), "--no-open"]);
        assert_eq!(code, 2, "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(file.to_str().unwrap()), "{err}");
    }
    // no report in the folder: says how to get one
    let (code, err) = run(&["view", "--recordings", dir.path().to_str().unwrap(), "--no-open"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("report.json") && err.contains("vservo report"), "{err}");
}

#[test]
fn run_serve_streams_the_run_live_then_serves_until_ctrl_c() {
    let dir = tempfile::tempdir().unwrap();
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(manifest_dir().join("scenarios/paper_pbvs_epnp.json")).unwrap())
            .unwrap();
    s["pbvs"]["max_steps"] = 30.into();
    let scenario = dir.path().join("served.json");
    std::fs::write(&scenario, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    let (web, grpc) = (free_port().to_string(), free_port().to_string());
    let mut serve = Running::start(&[
        "run",
        scenario.to_str().unwrap(),
        "--serve",
        "--no-open",
        "--web-port",
        &web,
        "--grpc-port",
        &grpc,
        "--realtime",
        "0",
    ]);
    serve.wait_for("serving Rerun's web viewer", START);
    serve.wait_for("Ctrl-C to stop serving", START);
    // the recording and its blueprint, and the 30 steps' chunks
    let (got, payload) = receive(grpc.parse().unwrap(), Duration::from_secs(30), |c| {
        c.0 >= 2 && c.2 >= 1 && c.1 > 20
    });
    assert!(got.0 >= 2 && got.2 >= 1 && got.1 > 20, "{got:?}");
    assert!(contains(&payload, "vservo-paper_pbvs_epnp"));
    assert!(
        !Path::new(&manifest_dir()).join("recordings/served.rrd").exists(),
        "nothing saved"
    );
    serve.interrupt();
    assert_eq!(serve.exit_code(Duration::from_secs(10)), 0, "{:?}", serve.stdout);
}

#[test]
fn watch_serve_streams_each_run_to_the_same_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(manifest_dir().join("scenarios/paper_pbvs_epnp.json")).unwrap())
            .unwrap();
    s["pbvs"]["max_steps"] = 20.into();
    let scenario = dir.path().join("watched.json");
    let text = serde_json::to_string_pretty(&s).unwrap();
    std::fs::write(&scenario, &text).unwrap();
    let (web, grpc) = (free_port().to_string(), free_port().to_string());
    let mut watch = Running::start(&[
        "watch",
        scenario.to_str().unwrap(),
        "--serve",
        "--no-open",
        "--web-port",
        &web,
        "--grpc-port",
        &grpc,
        "--realtime",
        "0",
    ]);
    watch.wait_for("streamed run 1", START);
    // a save: a second run, a second recording in the same proxy
    s["pbvs"]["gain"]["constant"] = 1.5.into();
    let tmp = dir.path().join("watched.json.swp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    std::fs::rename(&tmp, &scenario).unwrap();
    watch.wait_for("streamed run 2", START);
    // two recordings, each with its blueprint
    let (got, _) = receive(grpc.parse().unwrap(), Duration::from_secs(30), |c| c.0 >= 4 && c.2 >= 2);
    assert!(got.0 >= 4 && got.2 >= 2, "{got:?}");
    watch.interrupt();
    assert_eq!(watch.exit_code(Duration::from_secs(10)), 0, "{:?}", watch.stdout);
}
