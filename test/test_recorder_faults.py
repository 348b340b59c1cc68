"""The recorder on a full disk (issue 11): one ERROR line naming the file and the errno, exit
status 1, no traceback — on the kernel's own full device, ``/dev/full`` (every write fails
with ENOSPC)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState

from clid_ros.bag.errors import BagError
from clid_ros.bag.writer import BagWriter
from clid_ros.nodes import common as c

from .rosutil import isolate_ros, probe

FULL = Path("/dev/full")
needs_dev_full = pytest.mark.skipif(not FULL.exists(), reason="no /dev/full")


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


@needs_dev_full
def test_writer_on_a_full_disk_raises_one_line_naming_file_and_errno() -> None:
    w = BagWriter(FULL, compression="none")
    w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
    w.write("/clid/y", b"\x00\x01\x00\x00" + b"\x00" * 64, 1, 1)
    with pytest.raises(BagError) as info:
        w.flush()
    msg = str(info.value)
    assert "\n" not in msg and "/dev/full" in msg and "ENOSPC" in msg and "errno 28" in msg
    with pytest.raises(BagError):  # failed for good: the same error again
        w.write("/clid/y", b"\x00\x01\x00\x00", 2, 2)
    w.close()  # releases the file, raises nothing
    w.close()


@needs_dev_full
@pytest.mark.ros
def test_recorder_on_a_full_disk_exits_1_with_one_error_line(tmp_path: Path) -> None:
    log = tmp_path / "recorder.log"
    cmd = [sys.executable, "-m", "clid_ros.nodes.run", "recorder", "--ros-args",
           "-p", f"path:={FULL}", "-p", "topics:=['/clid/y']",
           "-p", "flush_period:=0.05"]  # fmt: skip
    with open(log, "wb") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
    try:
        with probe() as pr:
            pub = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
            pr.wait_for(lambda: pub.get_subscription_count() >= 1, 30, "the recorder")
            for k in range(200):
                pub.publish(c.sample_msg(k * 1_000_000, ["y"], [float(k)]))
            pr.wait_for(lambda: proc.poll() is not None, 30, "the recorder to stop")
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    text = log.read_text()
    assert proc.returncode == 1, text
    assert "Traceback" not in text, text
    errors = [ln for ln in text.splitlines() if "ERROR" in ln]
    assert len(errors) == 1, errors
    assert "/dev/full" in errors[0] and "ENOSPC" in errors[0], errors
