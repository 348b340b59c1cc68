"""`clid identify` on a recording: throughput including reading and decoding the MCAP file.

Writes a synthetic SIMUBF recording of ``--samples`` samples in the suite's layout (``/clid/y``,
``/clid/u`` JointState messages serialised by rclpy, the controller description), then times
``clid identify FILE.mcap`` in this process as it runs (the recording streamed chunk by chunk
into the online identifier: reading, CDR decoding, stamp alignment and estimation interleaved,
then the validation), and apart from it a pass that only reads, decodes and aligns, so that the
share of each stage shows; then the read stage done the straightforward way (the mcap library's
``StreamReader``, field-by-field decoding, the aligner per message) as the baseline, and the
ratio.

    python benchmarks/identify_speed.py [--samples 200000] [--algorithm afcloe]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def write_recording(path: Path, samples: int) -> None:
    import numpy as np
    from estimator_speed import simubf_data
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from clid_ros.bag.writer import BagWriter
    from clid_ros.nodes.common import sample_msg

    y, r, u, ctrl = simubf_data(samples)
    x = r
    desc = {"type": "rst", "rst": ctrl.as_dict(), "linear": True, "injection": "setpoint",
            "sample_time": 0.001, "scenario": "simubf"}  # fmt: skip
    ts = 1_000_000
    with BagWriter(path) as w:
        w.add_topic("/clid/controller/description", "std_msgs/msg/String", [])
        w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
        w.add_topic("/clid/u", "sensor_msgs/msg/JointState", [])
        w.write(
            "/clid/controller/description",
            bytes(serialize_message(String(data=json.dumps(desc)))),
            0,
            0,
        )
        for k in range(samples):
            stamp = k * ts
            w.write(
                "/clid/y", bytes(serialize_message(sample_msg(stamp, ["y"], [y[k]]))), stamp, stamp
            )
            msg = sample_msg(stamp, ["u", "u_c", "r", "x"], [u[k], u[k], r[k], x[k]])
            w.write("/clid/u", bytes(serialize_message(msg)), stamp + 1, stamp)
    assert np.isfinite(y).all()


def baseline_load(path: Path) -> int:
    """The straightforward way, for the ratio: the mcap library's ``StreamReader``, each message
    decoded field by field (``JointStateDecoder.decode_with_velocity``) and paired by the
    estimator node's ``SampleAligner`` one message at a time (what ``clid identify`` did before
    the chunk walk, the layout-keyed decoder and the numpy pairing). Returns the number of paired
    samples."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from clid_ros.core.alignment import SampleAligner
    from clid_ros.wire import JointStateDecoder

    decoder = JointStateDecoder()

    aligner = SampleAligner(("y", "u"), 1_000_000)
    topics: dict[int, str] = {}
    n = 0
    with open(path, "rb") as fh:
        for rec in StreamReader(fh).records:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message) and topics.get(rec.channel_id) in ("/clid/y", "/clid/u"):
                stamp, names, pos, _ = decoder.decode_with_velocity(rec.data)
                kind = "y" if topics[rec.channel_id] == "/clid/y" else "u"
                n += len(aligner.add(kind, stamp, dict(zip(names, pos, strict=False))))
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--algorithm", default="afcloe")
    args = ap.parse_args()
    from clid_ros.bag.loopdata import LoopRecording
    from clid_ros.core.estimators import EstimatorConfig
    from clid_ros.core.identification import IdentifyRequest, run_identification
    from clid_ros.core.online import Events

    class Timed(Events):
        """Notes when the last block of estimates came (the validation follows)."""

        t_last = 0.0

        def block(self, *_: object) -> None:
            self.t_last = time.perf_counter()

    path = Path(tempfile.mkdtemp()) / "long.mcap"
    t0 = time.perf_counter()
    write_recording(path, args.samples)
    t_write = time.perf_counter() - t0
    size = path.stat().st_size
    cfg = EstimatorConfig(args.algorithm, 2, 2, 0)
    src = LoopRecording(path)
    rst = src.recorded_rst
    assert rst is not None
    req = IdentifyRequest(cfg, rst, "setpoint")
    run_identification(LoopRecording(path), req)  # compile/load the kernel outside the timing
    timed = Timed()
    t0 = time.perf_counter()
    _, val, res = run_identification(src, req, events=timed)
    total = time.perf_counter() - t0
    t_val = time.perf_counter() - t0 - (timed.t_last - t0)
    t0 = time.perf_counter()
    rec = LoopRecording(path)
    al = rec.aligner()
    for batch in rec.batches():
        al.add_batch(batch)
    t_read = time.perf_counter() - t0
    t_est = total - t_val - t_read
    n = res["samples"]
    t0 = time.perf_counter()
    n_base = baseline_load(path)
    t_base = time.perf_counter() - t0
    assert n_base == n == al.counters.samples, (n_base, n)
    print(f"recording: {n:,} samples, {2 * n + 1:,} messages, {size / 1e6:.1f} MB "
          f"(written in {t_write:.1f} s)")  # fmt: skip
    print(f"clid identify --algorithm {args.algorithm}: {n / total:,.0f} samples/s overall "
          f"({total:.2f} s; validation on the last {val.samples:,} samples)")  # fmt: skip
    for name, t in (("read + decode + align", t_read), ("estimation", t_est),
                    ("validation", t_val)):  # fmt: skip
        print(f"  {name:<22}{t:8.3f} s  {100 * t / total:5.1f} %  ({n / t:,.0f} samples/s)")
    print(f"baseline read + decode + align (mcap StreamReader, field-by-field CDR, aligner per "
          f"message): {t_base:.3f} s ({n / t_base:,.0f} samples/s)")  # fmt: skip
    print(f"read + decode + align vs baseline: x{t_base / t_read:.1f}")


if __name__ == "__main__":
    main()
