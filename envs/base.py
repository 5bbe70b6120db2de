"""A small MuJoCo scene environment: model and data, stepping, rendering, seeding, state.

The task (``lift.py``) only defines spaces, reset randomisation, observations, reward and
``evaluate()``. This base owns what every MuJoCo task needs, in the style of Gymnasium's own
MuJoCo environments: the compiled scene (one per object, cached), ``mj_step`` in one call per
control step, renderers created lazily in the process that uses them, exact state get/set, and
pickling by configuration plus state (renderers and GL contexts never travel).
"""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium
import mujoco
import numpy as np

from masslift.assets.object_asset import ObjectAsset
from masslift.envs.config import RENDER_MODES, LiftConfig
from masslift.envs.scene import Scene, SceneCache, SceneCameras, kinect_at_size, viewer_camera
from masslift.sensor.camera import KinectCamera, RGBDFrame, RGBDRenderer

# Everything mj_step reads: time, qpos, qvel, act, warm start, ctrl and applied forces.
STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)
# MuJoCo's state vector leaves out which trees sleep; a resting object that sleeps in one run
# and wakes in its replay drifts away from it, and a replay must match bit for bit, so the
# sleep bookkeeping travels with the state.
# A sleeping tree also keeps the smooth acceleration of its last awake step: MuJoCo (4.2 at
# least) does not recompute it while the tree sleeps and the next mj_step carries it into qacc
# and the warm start, so a restored env that recomputed it from the awake state would diverge
# in the last bits once the object wakes.
_SLEEP_ARRAYS = (
    "tree_asleep", "tree_awake", "body_awake", "body_awake_ind", "parent_awake_ind",
    "dof_awake_ind", "qacc_smooth",
)  # fmt: skip
_SLEEP_COUNTS = ("ntree_awake", "nbody_awake", "nparent_awake", "nv_awake")
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


class MujocoSceneEnv(gymnasium.Env):
    """Base class: subclasses call ``_use_asset`` in ``reset`` and ``_simulate`` in ``step``."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 25}

    def __init__(self, config: LiftConfig, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {render_mode!r} not in {RENDER_MODES} or None")
        self.config = config
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": config.control_hz}
        self.cameras = SceneCameras(
            kinect_obs=kinect_at_size(config.image_width, config.image_height),
            viewer=viewer_camera(config.render_width, config.render_height),
        )
        self._cache = SceneCache(config.model_cache_size, config.max_grip_force_n, self.cameras)
        self._scene: Scene | None = None
        self._renderers: dict[str, RGBDRenderer] = {}
        self._viewer: Any = None  # mujoco.viewer.Handle, opened by the first human render

    # -- the current scene ---------------------------------------------------------------
    @property
    def scene(self) -> Scene:
        if self._scene is None:
            raise RuntimeError("call reset() before using the environment")
        return self._scene

    @property
    def model(self) -> mujoco.MjModel:
        return self.scene.model

    @property
    def data(self) -> mujoco.MjData:
        return self.scene.data

    @property
    def asset(self) -> ObjectAsset:
        return self.scene.asset

    def _use_asset(self, asset: ObjectAsset) -> Scene:
        """Make ``asset``'s scene current (compiled on first use) and reset its data."""
        scene = self._cache.get(asset)
        if scene is not self._scene:
            self._scene = scene
            for renderer in self._renderers.values():
                renderer.set_model(scene.model)
            if self._viewer is not None:  # a passive viewer is bound to one model
                self._viewer.close()
                self._viewer = None
        mujoco.mj_resetData(scene.model, scene.data)
        return scene

    def _simulate(self, nstep: int) -> None:
        """Advance the physics ``nstep`` steps with the current controls, in one C call.

        A final ``mj_forward`` makes contacts, forces and body poses describe the state the
        agent observes (``mj_step`` leaves them one substep behind); it does not change the
        trajectory, because the next ``mj_step`` recomputes them from the same state.
        """
        model, data = self.scene.model, self.scene.data
        mujoco.mj_step(model, data, nstep)
        mujoco.mj_forward(model, data)
        if data.warning[_BADQACC].number:
            # MuJoCo silently resets diverged data; a benchmark must not count it as an episode.
            raise RuntimeError(
                f"simulation diverged at t={data.time:.3f} s with object {self.asset.id!r} "
                f"(bad acceleration in dof {data.warning[_BADQACC].lastinfo})"
            )

    # -- rendering ---------------------------------------------------------------------------
    def render_camera(
        self,
        name: str,
        mask_geoms: np.ndarray | None = None,
        T_world_cam: np.ndarray | None = None,
    ) -> RGBDFrame:
        """Render scene camera ``name`` ("kinect_obs", "kinect_sensor" or "viewer"), at its pose
        in the scene or at ``T_world_cam`` (4, 4, OpenCV axes) with its intrinsics."""
        renderer = self._renderers.get(name)
        if renderer is None:
            camera: KinectCamera = getattr(self.cameras, name)
            renderer = RGBDRenderer(self.scene.model, camera)
            self._renderers[name] = renderer
        return renderer.render(
            self.scene.data, name, T_world_cam=T_world_cam, mask_geoms=mask_geoms
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.render_camera("viewer").rgb
        if self.render_mode == "human":
            if self._viewer is None:
                import mujoco.viewer

                headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
                if sys.platform.startswith("linux") and headless:
                    # GLFW would abort or hang the process rather than raise.
                    raise RuntimeError(
                        "render_mode='human' needs a display (DISPLAY is not set): use "
                        "render_mode='rgb_array' on headless machines"
                    )
                try:
                    self._viewer = mujoco.viewer.launch_passive(self.scene.model, self.scene.data)
                except Exception as e:  # GLFW raises bare exceptions without a display
                    raise RuntimeError(
                        f"render_mode='human' cannot open MuJoCo's viewer ({e}); it needs a "
                        "display: use render_mode='rgb_array' on headless machines"
                    ) from None
            self._viewer.sync()
        return None

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # -- state ---------------------------------------------------------------------------------
    def _get_task_state(self) -> dict[str, Any]:
        """Subclass hook: the task's own per-episode state (copies)."""
        return {}

    def _set_task_state(self, state: dict[str, Any]) -> None:
        """Subclass hook: restore what ``_get_task_state`` returned."""

    def get_state(self) -> dict[str, Any]:
        """Everything that determines the future of the episode, as fresh arrays.

        ``set_state(get_state())`` followed by the same actions replays the same transitions
        bit for bit (the physics warm start and actuator filter states included).
        """
        scene = self.scene
        physics = np.empty(mujoco.mj_stateSize(scene.model, STATE_SPEC))
        mujoco.mj_getState(scene.model, scene.data, physics, STATE_SPEC)
        data = scene.data
        sleep = {k: getattr(data, k).copy() for k in _SLEEP_ARRAYS}
        sleep |= {k: int(getattr(data, k)) for k in _SLEEP_COUNTS}
        return {
            "asset": scene.asset,
            "physics": physics,
            "object_friction": scene.model.geom_friction[scene.idx.object_geoms].copy(),
            "sleep": sleep,
            "task": self._get_task_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from ``get_state`` (possibly of another env with the same config)."""
        try:
            asset, physics = state["asset"], np.asarray(state["physics"], dtype=np.float64)
            friction = np.asarray(state["object_friction"], dtype=np.float64)
            sleep, task = state["sleep"], state["task"]
        except (KeyError, TypeError) as e:
            raise ValueError(f"set_state: not a state from get_state() ({e!r})") from None
        scene = self._use_asset(asset)
        expected = mujoco.mj_stateSize(scene.model, STATE_SPEC)
        if physics.shape != (expected,):
            raise ValueError(
                f"set_state: physics has shape {physics.shape}, expected ({expected},)"
            )
        if friction.shape != scene.base_friction.shape:
            raise ValueError(
                f"set_state: object_friction has shape {friction.shape}, "
                f"expected {scene.base_friction.shape}"
            )
        scene.model.geom_friction[scene.idx.object_geoms] = friction
        mujoco.mj_setState(scene.model, scene.data, physics, STATE_SPEC)
        mujoco.mj_forward(scene.model, scene.data)
        self._set_task_state(task)
        # Last: mj_forward wakes every tree, the next mj_step must see the saved sleep state.
        for key in _SLEEP_ARRAYS:
            getattr(scene.data, key)[:] = sleep[key]
        for key in _SLEEP_COUNTS:
            setattr(scene.data, key, sleep[key])

    # -- pickling: configuration + state, never GL or viewer handles -------------------------
    def _init_kwargs(self) -> dict[str, Any]:
        """Subclass hook: the keyword arguments that rebuild this env."""
        return {"config": self.config, "render_mode": self.render_mode}

    def __getstate__(self) -> dict[str, Any]:
        return {
            "init_kwargs": self._init_kwargs(),
            "np_random": self._np_random,
            "np_random_seed": self._np_random_seed,
            "state": None if self._scene is None else self.get_state(),
        }

    def __setstate__(self, pickled: dict[str, Any]) -> None:
        type(self).__init__(self, **pickled["init_kwargs"])
        self._np_random = pickled["np_random"]
        self._np_random_seed = pickled["np_random_seed"]
        if pickled["state"] is not None:
            self.set_state(pickled["state"])


def unwrap_scene_env(env: gymnasium.Env) -> MujocoSceneEnv:
    """``env.unwrapped``, checked to be a masslift env (with ``config``, ``asset``, ...)."""
    base = env.unwrapped
    if not isinstance(base, MujocoSceneEnv):
        raise TypeError(f"{type(base).__name__} is not a masslift env (MujocoSceneEnv)")
    return base
