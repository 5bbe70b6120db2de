"""Videos of episodes: the env's ``rgb_array`` frames, annotated, as MP4 or GIF.

``masslift rollout --video PATH`` and ``masslift rl eval --video PATH`` both end here: they make
their env with ``RENDER_OPTIONS`` and run the first ``--video-episodes`` episodes of their plan
through :func:`record_plan`. An :class:`EpisodeRecorder` keeps a frame after each reset and each
control step (through ``GraspTaskEnv.control_observer``, so the many control steps inside one
step of a grip task are filmed too), subsampled to about ``TARGET_FPS``, and writes on it the
prior (its mass and sigma, or "no prior"), the true mass and the commanded and measured grip
force; the last frame of an episode stays ``OUTCOME_HOLD_S`` with the outcome (lifted, crushed,
slipped, ...) from ``evaluate()``. Physics, policies and the rendering are deterministic, so the
same seeds give the same frames. MP4 is encoded by ffmpeg (``imageio-ffmpeg``), GIF by pillow.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

VIDEO_SUFFIXES = (".mp4", ".gif")
TARGET_FPS = 25.0  # smooth enough to see a slip; a 25 Hz env keeps every control step
# Rendered at this size directly (LiftConfig.render_width/height): small files, cheap renders.
RENDER_OPTIONS: dict[str, Any] = {
    "render_mode": "rgb_array",
    "render_width": 320,
    "render_height": 240,
}
OUTCOME_HOLD_S = 1.0  # long enough to read the outcome before the next episode starts
FONT_SIZE_PX = 11
LINE_HEIGHT_PX = 13
# evaluate()'s outcome (success or its failure_cause) as the video says it; a carry's success
# is a placing.
OUTCOME_TEXT = {"success": "lifted", "crushed": "crushed", "slipped": "slipped",
                "not grasped": "not grasped", "grasped, not held": "not lifted",
                "not placed in time": "not placed in time"}  # fmt: skip
SUCCESS_RGBA, FAILURE_RGBA = (70, 220, 90, 255), (255, 90, 70, 255)


def check_video_path(path: Path | str) -> Path:
    """``path`` if a video can be written there (a .mp4 or .gif in an existing folder), before
    any episode runs; ValueError / FileNotFoundError naming the path otherwise."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(
            f"video {str(path)!r}: unknown format {path.suffix or '(no extension)'!r}; "
            f"the name must end in {' or '.join(VIDEO_SUFFIXES)}"
        )
    if not path.parent.is_dir():
        raise FileNotFoundError(f"video {str(path)!r}: folder {str(path.parent)!r} does not exist")
    return path


def frame_stride(control_dt_s: float) -> int:
    """Control steps per kept frame: the one nearest ``TARGET_FPS``, at least 1."""
    return max(1, round(1.0 / (control_dt_s * TARGET_FPS)))


def outcome_text(ev: dict[str, Any]) -> str:
    what = "success" if ev["success"] else str(ev["failure_cause"])
    if what == "success" and "placed" in ev:
        return "placed"
    return OUTCOME_TEXT[what]


def frame_lines(ev: dict[str, Any], command_n: float, time_s: float) -> list[str]:
    """The text of one frame: object and time, the prior, the true mass, the grip force."""
    prior_kg, sigma = ev["mass_prior_kg"], ev["mass_prior_sigma_log"]
    if math.isnan(prior_kg):
        prior = "no prior"
    else:
        spread = "no sigma" if math.isnan(sigma) else f"sigma {sigma:.2f}"
        prior = f"prior {prior_kg:.3g} kg ({spread})"
    return [
        f"{ev['object_id']}  t {time_s:.2f} s",
        prior,
        f"true mass {ev['object_mass_kg']:.3g} kg",
        # + 0.0: no "-0.0 N" where the squeeze is a negative zero.
        f"grip commanded {command_n:.1f} N, measured {ev['grip_force_n'] + 0.0:.1f} N",
    ]


def annotate(rgb: np.ndarray, lines: Sequence[str], result: str | None = None,
             success: bool = False) -> np.ndarray:  # fmt: skip
    """``rgb`` (H, W, 3) uint8 with ``lines`` on a dark band at the top and, with ``result``,
    the outcome in colour below them; a new array."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(np.ascontiguousarray(rgb))
    draw = ImageDraw.Draw(image, "RGBA")
    font = ImageFont.load_default(size=FONT_SIZE_PX)
    rows = len(lines) + (result is not None)
    draw.rectangle((0, 0, image.width, 4 + rows * LINE_HEIGHT_PX), fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        draw.text((4, 2 + i * LINE_HEIGHT_PX), line, fill=(255, 255, 255, 255), font=font)
    if result is not None:
        colour = SUCCESS_RGBA if success else FAILURE_RGBA
        draw.text((4, 2 + len(lines) * LINE_HEIGHT_PX), f"outcome: {result}", fill=colour,
                  font=font)  # fmt: skip
    return np.asarray(image)


class EpisodeRecorder:
    """Films the episodes of ``env`` (made with ``RENDER_OPTIONS``) while attached: ``frames``
    (annotated (H, W, 3) uint8 arrays, 0.23 MB each at 320 x 240: ~50 MB for an 8 s episode,
    kept in memory until written) at ``fps``; :meth:`write` ends the last episode and encodes
    them."""

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        if self.env.render_mode != "rgb_array":
            raise ValueError("EpisodeRecorder needs an env made with render_mode='rgb_array'")
        dt = self.env.config.control_dt_s
        self.stride = frame_stride(dt)
        self.fps = 1.0 / (dt * self.stride)
        self.frames: list[np.ndarray] = []
        self._steps = 0  # control steps of the current episode
        self._raw: np.ndarray | None = None  # the episode's latest kept frame, before the text
        # The episode's latest evaluate(), commanded force (N) and time (s): the last frame's text.
        self._latest: tuple[dict[str, Any], float, float] | None = None
        self.env.control_observer = self._observe

    def _observe(self, ev: dict[str, Any], reset: bool) -> None:
        if reset:
            self.end_episode()
            self._steps = 0
        else:
            self._steps += 1
        self._latest = (ev, self.env.grip_command_n, self._steps * self.env.config.control_dt_s)
        if self._steps % self.stride == 0:
            self._raw = self.env.render()
            self.frames.append(annotate(self._raw, frame_lines(*self._latest)))

    def end_episode(self) -> None:
        """Hold the episode's last frame, with its final text and outcome, for
        ``OUTCOME_HOLD_S`` (a no-op between episodes)."""
        if self._latest is None or self._raw is None:
            return
        ev = self._latest[0]
        final = annotate(
            self._raw, frame_lines(*self._latest), outcome_text(ev), bool(ev["success"])
        )
        # The same array repeated: holding costs no memory.
        self.frames.extend([final] * max(1, round(OUTCOME_HOLD_S * self.fps)))
        self._latest = self._raw = None

    def write(self, path: Path) -> Path:
        """End the episode and write ``frames`` to ``path`` (.mp4 or .gif); detaches."""
        self.end_episode()
        if self.env.control_observer == self._observe:
            self.env.control_observer = None
        return write_video(path, self.frames, self.fps)


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float) -> Path:
    """``frames`` (equal-sized (H, W, 3) uint8) as an MP4 (H.264) or GIF at ``fps``, written to
    a temporary file beside ``path`` and renamed: an interrupted write leaves no torn video."""
    import imageio.v3 as iio

    path = check_video_path(path)
    if not frames:
        raise ValueError(f"video {str(path)!r}: no frames to write (no episode ran)")
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            # Pillow's GIF stores a frame's duration in whole centiseconds.
            iio.imwrite(tmp, np.stack(frames), plugin="pillow", duration=1000.0 / fps, loop=0)
        else:
            # yuv420p: the pixel format every player decodes; 320 x 240 is a whole number of
            # 16-pixel macro blocks, so ffmpeg does not resize.
            iio.imwrite(tmp, np.stack(frames), plugin="FFMPEG", fps=fps, codec="libx264",
                        pixelformat="yuv420p", macro_block_size=16)  # fmt: skip
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def record_plan(env, policy, episodes, max_steps: int, path: Path) -> list[dict[str, Any]]:
    """``episodes.run_plan`` of ``episodes`` (``(k, seed, object_id)``) with ``env`` (made with
    ``RENDER_OPTIONS``; closed at the end) filmed into ``path``; the episodes' records."""
    from masslift.envs.episodes import run_plan

    recorder = EpisodeRecorder(env)
    records = run_plan(env, policy, episodes, max_steps)
    recorder.write(path)
    return records
