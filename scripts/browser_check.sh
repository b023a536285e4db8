#!/usr/bin/env bash
# Open the web viewer that `vservo view` serves in a real browser and take a picture of
# the screen: Debian's Chromium, not headless (headless Chromium shows only the
# viewer's loading screen), on a virtual X display (Xvfb), WebGL through SwiftShader.
#
# Usage: scripts/browser_check.sh [OUT.png] [FILE.rrd ...]
#   OUT.png   default docs/web_viewer.png
#   FILE.rrd  default: the report's recordings (recordings/report.json)
# Environment: VSERVO_BIN (default target/release/vservo, built if missing),
#   WAIT (the longest wait, in seconds, for the page to load the viewer and connect to
#   the recordings' proxy, default 180), SETTLE (seconds to let it draw after that,
#   default 20), SIZE (screen size, default 1600x1000), CHROMIUM_EXTRA_FLAGS (more flags).
# First use installs the Debian packages chromium, xvfb and x11-apps (xwd) when
# missing (needs root or sudo). Exit code 1 when the viewer in the page never
# connected to the proxy (it connects only once the wasm viewer runs) or no picture
# could be taken.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/web_viewer.png}
shift || true
bin=${VSERVO_BIN:-target/release/vservo}
wait_s=${WAIT:-180}
settle_s=${SETTLE:-20}
size=${SIZE:-1600x1000}
width=${size%x*}
height=${size#*x}

if [ ! -x "$bin" ]; then
  cargo build --release --locked
fi
missing=()
command -v chromium >/dev/null || missing+=(chromium)
command -v Xvfb >/dev/null || missing+=(xvfb)
command -v xwd >/dev/null || missing+=(x11-apps)
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" = 0 ] || sudo=sudo
  echo "installing ${missing[*]} (Debian packages)" >&2
  ($sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}") >/dev/null
fi

work=$(mktemp -d)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
web_port=$(free_port)
grpc_port=$(free_port)

# 1. the server, with the recordings
"$bin" view "$@" --no-open --web-port "$web_port" --grpc-port "$grpc_port" >"$work/view.log" 2>&1 &
pids+=($!)
url=""
for _ in $(seq 1 600); do
  url=$(grep -o 'http://127\.0\.0\.1:[0-9]*/?url=[^ ]*' "$work/view.log" || true)
  [ -n "$url" ] && break
  kill -0 "${pids[0]}" 2>/dev/null || { cat "$work/view.log" >&2; exit 1; }
  sleep 0.1
done
[ -n "$url" ] || { echo "browser_check: vservo view printed no URL" >&2; cat "$work/view.log" >&2; exit 1; }
echo "serving: $url" >&2

# 2. a virtual display and the browser on the page
display=":$((90 + RANDOM % 400))"
Xvfb "$display" -screen 0 "${width}x${height}x24" -nolisten tcp >"$work/xvfb.log" 2>&1 &
pids+=($!)
sleep 1
# The machine may have no outside network: a fresh profile, and nothing that phones home.
# --no-sandbox: Chromium refuses to run as root without it; --test-type hides the
# warning bar it then shows. --force-dark-mode: the viewer follows the system's theme,
# and vservo's colours are made for the dark one (truth and desired are white).
DISPLAY=$display chromium \
  --no-sandbox --test-type --enable-unsafe-swiftshader --ignore-gpu-blocklist \
  --user-data-dir="$work/profile" --no-first-run --no-default-browser-check \
  --disable-background-networking --disable-component-update --disable-sync \
  --disable-features=Translate,MediaRouter --password-store=basic \
  --force-dark-mode --window-position=0,0 --window-size="$width,$height" \
  ${CHROMIUM_EXTRA_FLAGS:-} "$url" >"$work/chromium.log" 2>&1 &
pids+=($!)
# the wasm viewer, once it runs, reads the recordings from the proxy: wait for that
connected=""
for _ in $(seq 1 "$wait_s"); do
  if ss -Htn state established "( dport = :$grpc_port )" 2>/dev/null | grep -q .; then
    connected=yes
    break
  fi
  sleep 1
done
if [ -z "$connected" ]; then
  echo "browser_check: the page did not connect to the proxy within ${wait_s} s (loading screen only?)" >&2
  DISPLAY=$display xwd -root -silent >"$work/screen.xwd" 2>/dev/null || true
  exit 1
fi
echo "the viewer is connected to the proxy; letting it draw for ${settle_s} s" >&2
sleep "$settle_s"

# 3. the picture of the screen (xwd), as PNG
DISPLAY=$display xwd -root -silent >"$work/screen.xwd"
mkdir -p "$(dirname "$out")"
python3 - "$work/screen.xwd" "$out" <<'PY'
# XWD (X Window Dump, ZPixmap, 24/32-bit TrueColor) to PNG, with the standard library.
import struct, sys, zlib
data = open(sys.argv[1], "rb").read()
h = struct.unpack(">25I", data[:100])
header_size, _, fmt, depth, w, hgt = h[0], h[1], h[2], h[3], h[4], h[5]
byte_order, bpp, bpl, ncolors = h[7], h[11], h[12], h[19]
masks = h[14:17]
if fmt != 2 or bpp != 32 or masks != (0xFF0000, 0xFF00, 0xFF):
    sys.exit(f"unexpected XWD layout: format {fmt}, {bpp} bpp, masks {masks}")
pixels = data[header_size + 12 * ncolors:]
rows = []
coloured = 0
for y in range(hgt):
    row = pixels[y * bpl:y * bpl + 4 * w]
    if byte_order == 0:  # LSB first: B G R X
        b, g, r = row[0::4], row[1::4], row[2::4]
    else:  # MSB first: X R G B
        r, g, b = row[1::4], row[2::4], row[3::4]
    rgb = bytearray(3 * w)
    rgb[0::3], rgb[1::3], rgb[2::3] = r, g, b
    rows.append(b"\0" + bytes(rgb))
    if y % 2 == 0:  # strongly coloured pixels: the curves, the arm (not a grey loading screen)
        coloured += sum(1 for i in range(0, w, 2) if max(r[i], g[i], b[i]) - min(r[i], g[i], b[i]) > 100)
def chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)
png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, hgt, 8, 2, 0, 0, 0))
png += chunk(b"IDAT", zlib.compress(b"".join(rows), 9)) + chunk(b"IEND", b"")
open(sys.argv[2], "wb").write(png)
# a blank screen or the viewer's grey loading screen has none; the report's views ~3 000
if coloured < 300:
    sys.exit(f"browser_check: {sys.argv[2]} shows no coloured curves ({coloured} sampled pixels): blank or loading screen")
PY
echo "$out"
