"""The RealSense camera class without a camera: pyrealsense2.software_device() streams
synthetic colour frames with known pixels and intrinsics through the class, and a camera
node publishes them as bus frames that decode to the same image."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pyrealsense2 as rs
import pytest

from robograsp.bus.protocol import CameraFrame
from robograsp.hardware.realsense import QueueSource, RealSenseCamera, RealSenseConfig
from robograsp.nodes.camera_node import decode_jpeg, frames_of

W, H = 64, 48


class SoftwareCamera:
    """A software_device with one rgb8 colour stream, opened into a frame queue."""

    def __init__(self) -> None:
        self.device = rs.software_device()
        self.sensor = self.device.add_sensor("Color")
        intr = rs.intrinsics()
        intr.width, intr.height = W, H
        intr.fx, intr.fy, intr.ppx, intr.ppy = 50.0, 51.0, 31.5, 23.5
        intr.model = rs.distortion.none
        intr.coeffs = [0.0] * 5
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = rs.stream.color, 0, 0
        stream.width, stream.height, stream.fps, stream.bpp = W, H, 30, 3
        stream.fmt, stream.intrinsics = rs.format.rgb8, intr
        self.profile = self.sensor.add_video_stream(stream).as_video_stream_profile()
        self.queue = rs.frame_queue(4)
        self.sensor.open(self.profile)
        self.sensor.start(self.queue)
        self.n = 0

    def push(self, image: np.ndarray) -> None:
        frame = rs.software_video_frame()
        frame.pixels = np.ascontiguousarray(image).tobytes()
        frame.bpp, frame.stride = 3, W * 3
        frame.timestamp = 1000.0 + self.n
        frame.domain = rs.timestamp_domain.hardware_clock
        frame.frame_number = self.n
        frame.profile = self.profile
        self.sensor.on_video_frame(frame)
        self.n += 1

    def close(self) -> None:
        self.sensor.stop()
        self.sensor.close()


@pytest.fixture
def software_camera() -> Iterator[SoftwareCamera]:
    cam = SoftwareCamera()
    yield cam
    cam.close()


def test_synthetic_frames_read_back_exactly(software_camera: SoftwareCamera) -> None:
    camera = RealSenseCamera(RealSenseConfig(name="front", width=W, height=H),
                             QueueSource(software_camera.queue))
    camera.start()
    rng = np.random.default_rng(0)
    for _ in range(3):
        image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        software_camera.push(image)
        (got,) = camera.capture()
        np.testing.assert_array_equal(got.rgb, image)
        np.testing.assert_allclose(got.intrinsics,
                                   [[50.0, 0, 31.5], [0, 51.0, 23.5], [0, 0, 1]])
        assert got.camera == "front" and got.depth is None
    assert camera.capture() == [] and camera.timeouts == 1  # nothing pushed: no frame
    camera.stop()


def test_captures_become_bus_frames(software_camera: SoftwareCamera) -> None:
    camera = RealSenseCamera(RealSenseConfig(name="front", width=W, height=H, timeout_ms=500),
                             QueueSource(software_camera.queue))
    # A smooth image, so JPEG's loss stays small.
    yy, xx = np.mgrid[0:H, 0:W]
    image = np.stack([xx * 4, yy * 5, np.full_like(xx, 128)], axis=-1).astype(np.uint8)
    software_camera.push(image)
    (capture,) = camera.capture()
    (frame,) = frames_of(capture, seq=5, quality=95)
    back = CameraFrame.decode(frame.encode())
    assert (back.camera, back.encoding, back.width, back.height, back.seq) == (
        "front", "jpeg", W, H, 5)
    np.testing.assert_allclose(back.intrinsics, capture.intrinsics)
    assert np.abs(decode_jpeg(back.data).astype(int) - image).mean() < 2.0


def test_realsense_config_names_the_option() -> None:
    from robograsp.errors import ConfigError

    with pytest.raises(ConfigError, match="--fps"):
        RealSenseConfig(fps=25)
