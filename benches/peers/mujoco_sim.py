"""MuJoCo peer of `cargo bench --bench sim`: control steps/s of N Aliengo + Z1 worlds.

The same robot description (`../shared/robots/aliengo_z1/scene.xml`, derived from the same
vendor files as pfg's built-in robot), the same PD gains (legs Kp 80 / Kd 2, arm Kp 40 / Kd 1,
the vendor effort limits), 50 Hz control with `--dt` × `--substeps` physics steps, every joint
driven by the benchmark's slow sinusoid around the keyframe stance, `mujoco.rollout` on
`--threads` threads. Prints control steps/s (worlds × control steps / wall time), the median of
`--repeats` rollouts.

    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==4.0.0 numpy
    /tmp/mjvenv/bin/python benches/peers/mujoco_sim.py --worlds 256 --threads 2
"""

import argparse
import pathlib
import statistics
import time

import mujoco
import numpy as np
from mujoco import rollout


def main():
    ap = argparse.ArgumentParser()
    here = pathlib.Path(__file__).resolve()
    default_scene = here.parents[3] / "shared/robots/aliengo_z1/scene.xml"
    ap.add_argument("--scene", default=str(default_scene))
    ap.add_argument("--worlds", type=int, default=256)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--substeps", type=int, default=4)
    ap.add_argument("--control-steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()

    model = mujoco.MjModel.from_xml_path(a.scene)
    model.opt.timestep = a.dt
    # pfg's gains on every actuator: force = kp (ctrl - q) - kd qdot.
    for i in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        kp, kd = (40.0, 1.0) if name.startswith("z1_") else (80.0, 2.0)
        model.actuator_gainprm[i, 0] = kp
        model.actuator_biasprm[i, :3] = [0.0, -kp, -kd]

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    q0 = np.array([data.qpos[model.jnt_qposadr[model.actuator_trnid[i, 0]]] for i in range(model.nu)])

    nstep = a.control_steps * a.substeps
    ctrl = np.empty((a.worlds, nstep, model.nu))
    for k in range(a.control_steps):
        wave = q0 + 0.2 * np.sin(k * 0.1 + np.arange(model.nu))
        ctrl[:, k * a.substeps:(k + 1) * a.substeps, :] = wave
    init = np.tile(state0, (a.worlds, 1))
    datas = [mujoco.MjData(model) for _ in range(a.threads)]

    rollout.rollout(model, datas, init, ctrl, persistent_pool=True)  # warm-up
    times = []
    for _ in range(a.repeats):
        t = time.perf_counter()
        rollout.rollout(model, datas, init, ctrl, persistent_pool=True)
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    rate = a.worlds * a.control_steps / med
    print(f"mujoco {mujoco.__version__}: {a.worlds} worlds, dt {a.dt} x {a.substeps}, "
          f"{a.threads} threads: {rate:.0f} control steps/s (median of {a.repeats}, "
          f"{med * 1e3:.1f} ms per {a.control_steps} control steps)")


if __name__ == "__main__":
    main()
