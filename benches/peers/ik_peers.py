"""Peers of `cargo run --release --example ik_demo`: Algorithm-1 IK on the Unitree Z1 in pinocchio
and Robotics Toolbox for Python, timed next to pfg's own figures in the same run.

What it measures. The Z1 is loaded from the vendor URDF (`../shared/robots/z1/z1.urdf`, chain
`link00 -> link06`, read in place; Robotics Toolbox gets it with the mesh-only `<visual>` blocks
removed in memory, because it insists on finding the meshes). `--targets` configurations are drawn
uniformly within the joint limits (numpy `default_rng(--seed)`, so the set is not pfg's ChaCha8
set, but has the same distribution) and their FK poses become the targets. Every solver is given
each target twice: warm, from the true configuration plus U(-0.05, 0.05) rad per joint clamped into
the limits (what `ik_demo` does; `--noise gaussian` draws N(0, 0.05²) instead), and cold, from the
Z1 home configuration `[0, 0.785, -0.261, -0.523, 0, 0]` (pfg's `Z1_HOME`; `q = 0` sits on the
joint2/joint3 limits, where Algorithm 1 would freeze those joints).

Solvers (all single-threaded, one Python call per solve, each call timed on its own, garbage
collector off while timing). Each solve is timed on the wall clock (`perf_counter_ns`, as pfg's
`ik_demo` uses `Instant`), and the ratios peer/pfg are of those medians. As a check that a loaded
machine's preemption does not inflate the peers' longer solves, the thread's CPU time
(`thread_time_ns`) is read around the same call; it agrees with the wall clock up to the cost of
the readings themselves (a system call, about 1.5 µs on a VM), which it includes.

- `alg1/pinocchio`: Algorithm 1 as `src/kinematics/ik.rs` does it with `IkOptions::default()` --
  at most 10 iterations; `e = log6(T(q)^-1 T_t)` (body twist); `E = ½ eᵀ W e` with `W = I`;
  success when `E <= 1e-3`; Jacobian columns of joints on a limit zeroed; damping
  `λ = E + ½δ`, `δ = 0.002`; `dq = Jᵀ (J Jᵀ + λ I₆)⁻¹ e`; `q` clamped into the limits after every
  step; `q_real` (the warm start) returned on failure -- with `pin.computeJointJacobians` (one
  forward-kinematics pass that also fills the joint Jacobians), `pin.updateFramePlacement`,
  `pin.getFrameJacobian(..., LOCAL)` (the body Jacobian, what `pin.computeFrameJacobian` returns)
  and `pin.log6`, the 6×6 solve in numpy.
- `alg1/rtb`: the same loop with Robotics Toolbox's public `ets.eval` / `ets.jacobe` and an SE(3)
  log in numpy; `alg1/rtb-ckernel` calls the compiled kernels behind them
  (`roboticstoolbox._fknm_c.ETS_fkine` / `ETS_jacobe`) without the Python argument handling, the
  best case for a Python loop over Robotics Toolbox.
- Robotics Toolbox's own solvers (C++; each call does its whole iteration natively):
  `ets.ik_LM` (Chan damping, k = 1), `ets.ik_NR` and `ets.ik_GN` (pseudo-inverse), all with
  pfg's budget -- `ilimit = 10`, `slimit = 1` (one search from `q0`, no random restarts),
  `tol = 1e-3` on their own `E = ½ eᵀ e` (base-frame position / angle-axis error), joint limits
  enforced by rejection; `rtb ik_LM defaults` is `ik_LM` as shipped (30 iterations, up to 100
  random restarts, `tol = 1e-6`: more work, tighter result); `rtb ikine_LM (python)` is the
  pure-Python `ikine_LM` with pfg's budget on the first `--python-subset` targets.
  pinocchio has no IK solver of its own (its documentation's IK is the hand-written loop above).

Columns: success is each solver's own flag; `alg1 ok` re-checks every returned `q` with
Algorithm 1's criterion (`½|log6(T(q)^-1 T_t)|² <= 1e-3` and `q` within the limits); p60 position
and rotation errors are over the solver's successes, computed with pinocchio FK at the returned
`q`; `iters` is, for the Algorithm-1 rows, the mean number of steps before the accepted iterate
(pfg's `IkReport::iterations`, 10 on failure) and, for Robotics Toolbox's solvers, their own
count (which also counts the first evaluation, so it reads one higher for the same work).

pfg's figures come from the built `target/release/examples/ik_demo` (built with
`nice -n 19 cargo build --release --example ik_demo` if missing), run with the same
`--targets`/`--seed` immediately before and immediately after the peers; ratios are the peer's
wall-clock median µs/solve over the mean of the two pfg medians (range over the two runs in
brackets). pfg's
targets are its own ChaCha8 draw on its built-in Z1 (the same numbers as the URDF).

    python3 -m venv /tmp/ikpeers && /tmp/ikpeers/bin/pip install pin roboticstoolbox-python numpy
    nice -n 19 /tmp/ikpeers/bin/python benches/peers/ik_peers.py --targets 5000
"""

import argparse
import gc
import os
import pathlib
import platform
import re
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

HOME = np.array([0.0, 0.785, -0.261, -0.523, 0.0, 0.0])  # pfg's Z1_HOME
# IkOptions::default()
MAX_IT, TOL, DELTA, ERR_DAMPING = 10, 1e-3, 2e-3, 1.0
WEIGHTS_WV = np.ones(6)  # (ω, v) order as in pfg; all ones by default


def loadavg():
    with open("/proc/loadavg") as f:
        return f.read().strip()


def percentile(v, p):
    """pfg's ik_demo percentile: the ceil(p/100 · n)-th smallest value."""
    if len(v) == 0:
        return float("nan")
    v = sorted(v)
    return v[min(max(int(np.ceil(p / 100.0 * len(v))) - 1, 0), len(v) - 1)]


# ---------------------------------------------------------------- SE(3) log in numpy, (v, ω) order
def _vee(m):
    return np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def log3(r):
    c = min(max((np.trace(r) - 1.0) * 0.5, -1.0), 1.0)
    th = np.arccos(c)
    if th < 1e-8:
        return 0.5 * _vee(r), th
    if np.pi - th < 1e-6:
        b = 0.5 * (r + np.eye(3))
        i = int(np.argmax(np.diag(b)))
        axis = b[:, i] / np.sqrt(max(b[i, i], 1e-300))
        axis /= np.linalg.norm(axis)
        # sign: consistent with the (tiny) antisymmetric part when there is one
        if axis @ _vee(r) < 0.0:
            axis = -axis
        return th * axis, th
    return (th / (2.0 * np.sin(th))) * _vee(r), th


def log6_np(t):
    """log of a 4×4 rigid transform as (v, ω)."""
    w, th = log3(t[:3, :3])
    p = t[:3, 3]
    wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-6:
        coef = 1.0 / 12.0
    else:
        coef = (1.0 - th * np.sin(th) / (2.0 * (1.0 - np.cos(th)))) / (th * th)
    v_inv = np.eye(3) - 0.5 * wx + coef * (wx @ wx)
    return np.concatenate([v_inv @ p, w])


def inv_mul(a, b):
    """a⁻¹ b for 4×4 rigid transforms."""
    ra, pa = a[:3, :3], a[:3, 3]
    out = np.empty((4, 4))
    out[:3, :3] = ra.T @ b[:3, :3]
    out[:3, 3] = ra.T @ (b[:3, 3] - pa)
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


# ---------------------------------------------------------------- Algorithm 1, library-agnostic loop
SW = np.sqrt(np.concatenate([WEIGHTS_WV[3:], WEIGHTS_WV[:3]]))  # √W in (v, ω) order
I6 = np.eye(6)


def make_alg1(fk_jac_err, lo, hi):
    """Algorithm 1 around `fk_jac_err(q, target) -> (e (v, ω) body twist, J body Jacobian)`."""
    sw_col = SW[:, None]

    def solve(target, q_warm):
        q = np.clip(q_warm, lo, hi)
        for k in range(MAX_IT):
            e, jac = fk_jac_err(q, target)
            ew = e * SW
            cost = 0.5 * (ew @ ew)
            if cost <= TOL:
                return q, True, k
            jw = jac * sw_col
            jw[:, (q <= lo) | (q >= hi)] = 0.0
            lam = ERR_DAMPING * cost + 0.5 * DELTA
            dq = jw.T @ np.linalg.solve(jw @ jw.T + lam * I6, ew)
            q = np.clip(q + dq, lo, hi)
        return np.array(q_warm, dtype=float), False, MAX_IT

    return solve


# ---------------------------------------------------------------- models
def load_pinocchio(urdf, tip):
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    fid = model.getFrameId(tip)
    return model, data, fid


def load_rtb(urdf, base, tip):
    import roboticstoolbox as rtb
    from roboticstoolbox.models.URDF.URDFRobot import URDF_read

    def strip_visuals(text):  # meshes are not shipped with the URDF; kinematics do not use them
        return re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)

    elinks, name, _ = URDF_read(urdf, patch=strip_visuals)
    robot = rtb.Robot(elinks, name=name)
    return rtb, robot.ets(start=base, end=tip)


# ---------------------------------------------------------------- pfg's ik_demo
PFG_LINE = re.compile(
    r"^(warm|cold).*?success\s+([\d.]+)%\s+p60 pos (\S+) m\s+p60 rot (\S+) rad\s+"
    r"time/solve median (\S+) µs, mean (\S+) µs"
)


def run_pfg(repo, targets, seed):
    exe = repo / "target/release/examples/ik_demo"
    if not exe.exists():
        subprocess.run(
            ["nice", "-n", "19", "cargo", "build", "--release", "--example", "ik_demo"],
            cwd=repo, check=True,
        )
    out = subprocess.run(
        [str(exe), "--targets", str(targets), "--seed", str(seed), "--show", "0"],
        cwd=repo, check=True, capture_output=True, text=True,
    ).stdout
    res = {"raw": out}
    for line in out.splitlines():
        m = PFG_LINE.match(line)
        if m:
            res[m.group(1)] = dict(
                success=float(m.group(2)), p60_pos=float(m.group(3)), p60_rot=float(m.group(4)),
                median_us=float(m.group(5)), mean_us=float(m.group(6)),
            )
        elif line.startswith("batch of"):
            res["batch"] = line.strip()
    return res


# ---------------------------------------------------------------- benchmark driver
def main():
    here = pathlib.Path(__file__).resolve()
    repo = here.parents[2]
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--urdf", default=str(here.parents[3] / "shared/robots/z1/z1.urdf"))
    ap.add_argument("--base", default="link00")
    ap.add_argument("--tip", default="link06")
    ap.add_argument("--targets", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--warm-noise", type=float, default=0.05)
    ap.add_argument("--noise", choices=["uniform", "gaussian"], default="uniform")
    ap.add_argument("--python-subset", type=int, default=300,
                    help="targets given to the pure-Python rtb ikine_LM (0: skip)")
    ap.add_argument("--no-pfg", action="store_true", help="do not run ik_demo")
    a = ap.parse_args()

    print(f"date {time.strftime('%Y-%m-%d %H:%M:%S %Z')}  host {platform.node()}  "
          f"cpus {os.cpu_count()}  niceness {os.nice(0)}")
    print(f"loadavg at start: {loadavg()}")

    model, data, fid = load_pinocchio(a.urdf, a.tip)
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    n = model.nq
    try:
        rtb, ets = load_rtb(a.urdf, a.base, a.tip)
        import spatialmath
        rtb_version = f"roboticstoolbox-python {rtb.__version__} (spatialmath {spatialmath.__version__})"
    except Exception as exc:  # keep going with pinocchio alone
        rtb, ets, rtb_version = None, None, f"roboticstoolbox-python unavailable: {exc!r}"
    print(f"python {platform.python_version()}, numpy {np.__version__}, pinocchio {pin.__version__}, "
          f"{rtb_version}")
    print(f"URDF {a.urdf}: {n} joints {a.base} -> {a.tip}; limits lo {np.round(lo, 4).tolist()} "
          f"hi {np.round(hi, 4).tolist()}")

    # Targets: uniform configurations within the limits, their FK poses.
    rng = np.random.default_rng(a.seed)
    q_true = rng.uniform(lo, hi, size=(a.targets, n))
    if a.noise == "uniform":
        noise = rng.uniform(-a.warm_noise, a.warm_noise, size=q_true.shape)
    else:
        noise = rng.normal(0.0, a.warm_noise, size=q_true.shape)
    warm = np.clip(q_true + noise, lo, hi)
    cold = np.tile(HOME, (a.targets, 1))
    targets_se3, targets_h = [], []
    for q in q_true:
        pin.framesForwardKinematics(model, data, q)
        t = pin.SE3(data.oMf[fid])
        targets_se3.append(t)
        targets_h.append(np.ascontiguousarray(t.homogeneous))

    # Cross-checks: both libraries read the same kinematics, the numpy log matches pinocchio's.
    if ets is not None:
        fk_diff = max(np.abs(ets.eval(q) - targets_h[k]).max() for k, q in enumerate(q_true[:200]))
        jac_diff = max(
            np.abs(ets.jacobe(q) - pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)).max()
            for q in q_true[:200]
        )
        print(f"check: rtb vs pinocchio FK max |ΔT| {fk_diff:.1e}, body Jacobian max |ΔJ| {jac_diff:.1e}")
    log_diff = max(
        np.abs(log6_np(inv_mul(targets_h[k], targets_h[k + 1]))
               - pin.log6(targets_se3[k].actInv(targets_se3[k + 1])).vector).max()
        for k in range(min(200, a.targets - 1))
    )
    print(f"check: numpy log6 vs pin.log6 max diff {log_diff:.1e}")

    def errors(q, k):
        pin.framesForwardKinematics(model, data, q)
        t = data.oMf[fid]
        tt = targets_se3[k]
        e = pin.log6(t.actInv(tt)).vector * SW
        pos = np.linalg.norm(tt.translation - t.translation)
        rot = np.linalg.norm(pin.log3(t.rotation.T @ tt.rotation))
        inside = bool(np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9))
        return pos, rot, (0.5 * e @ e <= TOL) and inside

    # ---- solvers: each is (name, fn(k, q0) -> (q, success, iterations or None))
    def pin_fk_jac_err(q, target):
        # One forward pass for placements and joint Jacobians (pin.computeFrameJacobian(q, ...)
        # would compute the Jacobian without leaving the placements in `data`).
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
        return pin.log6(data.oMf[fid].actInv(target)).vector, jac

    alg1_pin = make_alg1(pin_fk_jac_err, lo, hi)
    solvers = [("alg1/pinocchio", lambda k, q0: alg1_pin(targets_se3[k], q0), None)]

    if ets is not None:
        from roboticstoolbox import _fknm_c

        def rtb_fk_jac_err(q, target):
            return log6_np(inv_mul(ets.eval(q), target)), ets.jacobe(q)

        fknm = ets._fknm
        c_fk, c_je = _fknm_c.ETS_fkine, _fknm_c.ETS_jacobe

        def rtbc_fk_jac_err(q, target):
            return log6_np(inv_mul(c_fk(fknm, q, None, None, True), target)), c_je(fknm, q, None)

        alg1_rtb = make_alg1(rtb_fk_jac_err, lo, hi)
        alg1_rtbc = make_alg1(rtbc_fk_jac_err, lo, hi)
        budget = dict(ilimit=MAX_IT, slimit=1, tol=TOL, joint_limits=True)

        def wrap(fn, **kw):
            def call(k, q0):
                s = fn(targets_h[k], q0=q0, **kw)
                return np.asarray(s.q, dtype=float), bool(s.success), s.iterations
            return call

        solvers += [
            ("alg1/rtb", lambda k, q0: alg1_rtb(targets_h[k], q0), None),
            ("alg1/rtb-ckernel", lambda k, q0: alg1_rtbc(targets_h[k], q0), None),
            ("rtb ik_LM (chan)", wrap(ets.ik_LM, method="chan", k=1.0, **budget), None),
            ("rtb ik_NR (pinv)", wrap(ets.ik_NR, pinv=True, **budget), None),
            ("rtb ik_GN (pinv)", wrap(ets.ik_GN, pinv=True, **budget), None),
            ("rtb ik_LM defaults", wrap(ets.ik_LM), None),
        ]
        if a.python_subset > 0:
            solvers.append(("rtb ikine_LM (python)", wrap(ets.ikine_LM, seed=a.seed, **budget),
                            min(a.python_subset, a.targets)))

    pfg_runs = []
    if not a.no_pfg:
        print(f"loadavg before pfg #1: {loadavg()}")
        pfg_runs.append(run_pfg(repo, a.targets, a.seed))

    rows = []
    t_peers = time.perf_counter()
    for name, fn, subset in solvers:
        count = subset or a.targets
        for start, seeds in (("warm", warm), ("cold", cold)):
            for k in range(min(50, count)):  # warm-up
                fn(k, seeds[k])
            times = np.empty(count)
            cpu = np.empty(count)
            results = []
            gc.disable()
            try:
                for k in range(count):
                    q0 = seeds[k]
                    c0 = time.thread_time_ns()
                    t0 = time.perf_counter_ns()
                    r = fn(k, q0)
                    t1 = time.perf_counter_ns()
                    cpu[k] = time.thread_time_ns() - c0
                    times[k] = t1 - t0
                    results.append(r)
            finally:
                gc.enable()
            ok = [k for k, r in enumerate(results) if r[1]]
            errs = [errors(r[0], k) for k, r in enumerate(results)]
            iters = [r[2] for r in results if r[2] is not None]
            rows.append(dict(
                name=name, start=start, count=count,
                success=100.0 * len(ok) / count,
                alg1_ok=100.0 * sum(e[2] for e in errs) / count,
                p60_pos=percentile([errs[k][0] for k in ok], 60.0),
                p60_rot=percentile([errs[k][1] for k in ok], 60.0),
                median_us=float(np.median(times)) / 1e3,
                mean_us=float(times.mean()) / 1e3,
                cpu_median_us=float(np.median(cpu)) / 1e3,
                iters=float(np.mean(iters)) if iters else float("nan"),
            ))
    t_peers = time.perf_counter() - t_peers

    if not a.no_pfg:
        print(f"loadavg before pfg #2: {loadavg()}")
        pfg_runs.append(run_pfg(repo, a.targets, a.seed))

    # ---- report
    print(f"\npeers took {t_peers:.1f} s; loadavg at end: {loadavg()}")
    if pfg_runs:
        print(f"\npfg ik_demo ({repo / 'target/release/examples/ik_demo'}, --targets {a.targets} "
              f"--seed {a.seed}), run before and after the peers:")
        for i, r in enumerate(pfg_runs, 1):
            for start in ("warm", "cold"):
                p = r.get(start)
                if p:
                    print(f"  run {i} {start}: success {p['success']:6.2f}%  p60 pos {p['p60_pos']:.2e} m  "
                          f"p60 rot {p['p60_rot']:.2e} rad  median {p['median_us']:.2f} µs  "
                          f"mean {p['mean_us']:.2f} µs")
            if "batch" in r:
                print(f"  run {i} {r['batch']}")
    pfg_med = {
        s: [r[s]["median_us"] for r in pfg_runs if s in r] for s in ("warm", "cold")
    }

    print("\nsolver                   start     N  success  alg1 ok  p60 pos m  p60 rot rad  iters"
          "  median µs  mean µs  ratio peer/pfg [range]  (cpu median µs)")
    for s in ("warm", "cold"):
        if pfg_med[s]:
            p = [r[s] for r in pfg_runs]
            m = np.mean(pfg_med[s])
            print(f"{'pfg ik_demo (mean of 2)':<24} {s:<5} {a.targets:5d}  "
                  f"{np.mean([x['success'] for x in p]):6.2f}%        -  "
                  f"{np.mean([x['p60_pos'] for x in p]):.2e}     {np.mean([x['p60_rot'] for x in p]):.2e}"
                  f"      -  {m:9.2f}  {np.mean([x['mean_us'] for x in p]):7.2f}        1")
    for r in rows:
        ratio, w = "", r["median_us"]
        if pfg_med[r["start"]]:
            meds = pfg_med[r["start"]]
            ratio = f"{w / np.mean(meds):7.1f}x [{w / max(meds):.1f}-{w / min(meds):.1f}]"
        iters = "     -" if np.isnan(r["iters"]) else f"{r['iters']:6.2f}"
        print(f"{r['name']:<24} {r['start']:<5} {r['count']:5d}  {r['success']:6.2f}%  {r['alg1_ok']:6.2f}%  "
              f"{r['p60_pos']:.2e}     {r['p60_rot']:.2e}  {iters}  {w:9.2f}  {r['mean_us']:7.2f}  "
              f"{ratio:<22}  ({r['cpu_median_us']:.2f})")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
