"""Speed of vservo from Python (the figures of docs/python.md), measured in one run:

1. `vservo.estimate("epnp", …)` per call beside OpenCV's `cv2.solvePnP(…, SOLVEPNP_EPNP)`
   on the same frames (the paper's cube, 8 points, and a cloud of 50), in alternating
   blocks so that both see the same machine;
2. the per-call overhead: the same frames through `estimate_batch` on one thread (the
   core's time per frame, the conversions amortised) subtracted from a call's time;
3. `estimate_batch` on 10⁴ frames on every core, beside a Python loop of `estimate` and
   beside `estimate_batch` on one thread;
4. the GIL: a Python thread calling `estimate` in a loop while another thread runs
   `estimate_batch` — it keeps running at the rate it has alone only if the batch has
   released the GIL.

Usage: python python/benches/bench_estimate.py [--quick]   (needs opencv-python-headless)
It is a benchmark, not a test: it prints numbers and checks nothing but that both
libraries find the same poses.
"""

import argparse
import os
import statistics
import subprocess
import sys
import threading
import time

import numpy as np

import vservo

K = (600.0, 600.0, 640.0, 512.0)
K_MATRIX = np.array([[K[0], 0.0, K[2]], [0.0, K[1], K[3]], [0.0, 0.0, 1.0]])


def rotation(w):
    theta = np.linalg.norm(w)
    k = w / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def cube():
    h = 0.05
    return np.array([[x, y, z] for z in (-h, h) for (x, y) in ((-h, -h), (-h, h), (h, h), (h, -h))])


def frames(count, n_points, seed=0, noise_px=0.5):
    """Seeded frames: the target 0.5–1.5 m away, turned up to ~35°, 0.5 px noise."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        points = cube() if n_points == 8 else rng.uniform(-0.1, 0.1, (n_points, 3))
        R = rotation(rng.uniform(-0.35, 0.35, 3))
        t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.5)])
        pc = points @ R.T + t
        pixels = np.column_stack([K[0] * pc[:, 0] / pc[:, 2] + K[2], K[1] * pc[:, 1] / pc[:, 2] + K[3]])
        out.append((points, pixels + rng.normal(0, noise_px, pixels.shape)))
    return out


def per_call_us(fn, data, blocks):
    """Median over blocks of the mean CPU time per call of this thread (µs): the time the
    call computes, whatever else the machine runs (a wall clock counts the time the thread
    waits for a core too). And the smallest block."""
    times = []
    for _ in range(blocks):
        start = time.thread_time()
        for obj, img in data:
            fn(obj, img)
        times.append((time.thread_time() - start) / len(data) * 1e6)
    return statistics.median(times), min(times)


def batch_one_thread_us(n_points, count, repeats):
    """`estimate_batch`'s CPU time per frame on one rayon thread (a fresh process: the
    pool's size is fixed when it starts)."""
    code = (
        "import sys, time, statistics; sys.path.insert(0, %r); import bench_estimate as b, vservo; "
        "d = b.frames(%d, %d, seed=1); ts = []\n"
        "for _ in range(%d):\n"
        "    s = time.process_time(); vservo.estimate_batch('epnp', b.K, d); ts.append(time.process_time() - s)\n"
        "print(statistics.median(ts) / len(d) * 1e6)"
    ) % (os.path.dirname(os.path.abspath(__file__)), count, n_points, repeats)
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = parser.parse_args()
    import cv2

    blocks = 3 if args.quick else 15
    print(f"vservo {vservo.__version__}, OpenCV {cv2.__version__}, numpy {np.__version__}, "
          f"Python {sys.version.split()[0]}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")

    # 1. per call, beside OpenCV, the same frames
    def vservo_epnp(obj, img):
        return vservo.estimate("epnp", K, obj, img)

    def opencv_epnp(obj, img):
        return cv2.solvePnP(obj, img, K_MATRIX, None, flags=cv2.SOLVEPNP_EPNP)

    print("\n1. per call (µs of CPU time, median of blocks; the smallest block in brackets)")
    for n_points in (8, 50):
        data = frames(200 if args.quick else 1000, n_points, seed=2)
        # both find the same pose (EPnP is the same algorithm): the comparison is fair
        worst = 0.0
        for obj, img in data[:100]:
            ok, _, tvec = opencv_epnp(obj, img)
            worst = max(worst, float(np.linalg.norm(vservo_epnp(obj, img).t - tvec.ravel())))
        ours, theirs = [], []
        for _ in range(blocks):  # alternate, so that both see the same load
            ours.append(per_call_us(vservo_epnp, data, 1)[0])
            theirs.append(per_call_us(opencv_epnp, data, 1)[0])
        o, c = statistics.median(ours), statistics.median(theirs)
        print(f"   {n_points:3d} points: vservo.estimate('epnp') {o:6.1f} [{min(ours):.1f}]   "
              f"cv2.solvePnP(SOLVEPNP_EPNP) {c:6.1f} [{min(theirs):.1f}]   ratio {o / c:.2f}   "
              f"(largest difference of t between the two: {worst * 1e3:.2g} mm)")

    # 2. overhead per call
    print("\n2. per-call overhead (µs): a call minus the core's time per frame (estimate_batch, 1 thread)")
    for n_points in (8, 50):
        data = frames(2000, n_points, seed=1)
        call, _ = per_call_us(vservo_epnp, data, blocks)
        core = batch_one_thread_us(n_points, 2000, blocks)
        access = per_call_us(lambda o, i, r=vservo_epnp(*data[0]): (r.R, r.t), data, blocks)[0]
        print(f"   {n_points:3d} points: call {call:.2f}, core {core:.2f}, overhead {call - core:.2f}; "
              f"reading .R and .t afterwards {access:.2f}")

    # 3. a batch of 10^4 frames
    count = 2000 if args.quick else 10_000
    print(f"\n3. {count} frames of the cube (ms, median of {max(3, blocks // 3)}; load {os.getloadavg()[0]:.1f})")
    data = frames(count, 8, seed=3)
    loop, loop_cpu, batch, batch_cpu = [], [], [], []
    for _ in range(max(3, blocks // 3)):
        start, cpu = time.perf_counter(), time.process_time()
        looped = [vservo.estimate("epnp", K, o, i) for o, i in data]
        loop.append(time.perf_counter() - start)
        loop_cpu.append(time.process_time() - cpu)
        start, cpu = time.perf_counter(), time.process_time()
        results, errors = vservo.estimate_batch("epnp", K, data)
        batch.append(time.perf_counter() - start)
        batch_cpu.append(time.process_time() - cpu)
    assert not errors and all(a.to_dict() == b.to_dict() for a, b in zip(looped, results))
    one = batch_one_thread_us(8, count, max(3, blocks // 3)) * count / 1e3
    lo, ba = statistics.median(loop) * 1e3, statistics.median(batch) * 1e3
    print(f"   Python loop of estimate: wall {lo:.0f}, CPU {statistics.median(loop_cpu) * 1e3:.0f}\n"
          f"   estimate_batch on {os.cpu_count()} threads: wall {ba:.0f}, CPU {statistics.median(batch_cpu) * 1e3:.0f}\n"
          f"   estimate_batch on 1 thread: CPU {one:.0f}\n"
          f"   speed-up (wall) over the loop {lo / ba:.2f}×; the threads' share (1-thread CPU / wall) {one / ba:.2f}×")

    # 4. the GIL: does a Python thread keep running during a batch?
    small = frames(200, 8, seed=4)

    def calls_per_s(stop):
        n, start = 0, time.perf_counter()
        while not stop.is_set():
            for o, i in small[:20]:
                vservo.estimate("epnp", K, o, i)
            n += 20
        return n / (time.perf_counter() - start)

    def alone(seconds):
        stop = threading.Event()
        threading.Timer(seconds, stop.set).start()
        return calls_per_s(stop)

    rate_alone = alone(1.0)
    stop = threading.Event()
    rate = {}
    worker = threading.Thread(target=lambda: rate.setdefault("r", calls_per_s(stop)))
    worker.start()
    start = time.perf_counter()
    batches = 0
    while time.perf_counter() - start < 1.0:
        vservo.estimate_batch("epnp", K, data[:2000])
        batches += 1
    stop.set()
    worker.join()
    print(f"\n4. the GIL: a Python thread's estimate calls per second alone {rate_alone:.0f}, "
          f"while another thread ran {batches} estimate_batch calls of 2000 frames {rate['r']:.0f} "
          f"({rate['r'] / rate_alone:.0%} of its rate alone; a batch holding the GIL would leave it ~0)")


if __name__ == "__main__":
    main()
