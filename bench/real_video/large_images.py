"""How many camera frames a best-effort subscriber receives, by image size and Fast DDS transport.

    .venv/bin/python -m bench.real_video.large_images [--frames 300] [--fps 30]

One process publishes ``--frames`` rgb8 images of N × N (best effort, depth 1) at ``--fps`` on
``/camera/image_raw``; another subscribes (best effort, depth 5, copying each image out as the
detector does) and counts. Each pair runs in a reserved domain with LOCALHOST discovery, for
N = 320 (307 kB) and 512 (786 kB), with Fast DDS's defaults (512 kB shared-memory segments),
``FASTDDS_BUILTIN_TRANSPORTS=LARGE_DATA`` and ``config/fastdds_large_images.xml``. The README's
"From a camera to /tf" quotes it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from face_filter.tools import processes

PROFILE = Path(__file__).resolve().parents[2] / "config" / "fastdds_large_images.xml"
SUBSCRIBER = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    rclpy.init()
    node = Node("large_images_subscriber")
    count = [0]
    def take(msg):
        count[0] += 1
        bytes(msg.data)
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(Image, "/camera/image_raw", take, qos)
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(count[0], flush=True)
    """
)
PUBLISHER = textwrap.dedent(
    """
    import sys, time, rclpy, numpy as np
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    size, frames, fps = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = Node("large_images_publisher")
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = node.create_publisher(Image, "/camera/image_raw", qos)
    while pub.get_subscription_count() < 1:
        time.sleep(0.05)
    time.sleep(1.0)
    data = np.random.default_rng(0).integers(0, 255, (size, size, 3), np.uint8).tobytes()
    start = time.monotonic()
    for i in range(frames):
        msg = Image(height=size, width=size, encoding="rgb8", step=3 * size)
        msg.data = data
        pub.publish(msg)
        while time.monotonic() < start + (i + 1) / fps:
            time.sleep(0.001)
    """
)
TRANSPORTS = {
    "default": {},
    "LARGE_DATA": {"FASTDDS_BUILTIN_TRANSPORTS": "LARGE_DATA"},
    "fastdds_large_images.xml": {"FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)},
}


def received(size: int, frames: int, fps: float, extra: dict, log_dir: Path) -> int:
    """Images the subscriber counted of ``frames`` published."""
    with processes.reserved_domain_id() as domain:
        env = {**processes.isolated_environment(domain, log_dir), **extra}
        listen_s = str(frames / fps + 8.0)
        with subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER, listen_s], env=env, stdout=subprocess.PIPE
        ) as subscriber:
            subprocess.run(
                [sys.executable, "-c", PUBLISHER, str(size), str(frames), str(fps)],
                env=env,
                check=True,
                timeout=frames / fps + 60,
            )
            out, _ = subscriber.communicate(timeout=float(listen_s) + 30)
    return int(out.split()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--fps", type=float, default=30.0)
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="large_images_") as tmp:
        for size in (320, 512):
            for name, extra in TRANSPORTS.items():
                count = received(size, args.frames, args.fps, extra, Path(tmp))
                rows.append({"size": size, "transport": name, "received": count})
                print(json.dumps({**rows[-1], "published": args.frames}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
