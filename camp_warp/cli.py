"""The ``camp-warp`` command line: demo, plan, validate, render, bench.

Exit codes: 0 success; 1 the plan failed or the trajectory is invalid; 2 bad input (a message on stderr says what);
130 interrupted (Ctrl-C: one line, the worker processes stopped). Progress goes to stderr, one line per planning
stage; ``--quiet`` silences it.
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LOG = logging.getLogger("camp_warp")


def _warn(text: str) -> None:
    print(f"camp-warp: warning: {text}", file=sys.stderr, flush=True)


def _say(args, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text, file=sys.stderr, flush=True)


def _scene(args, robot=None):
    """The scene named by --task/--seed or --scene."""
    import camp_warp as cw
    from camp_warp.errors import InputError

    _one_scene(args)
    if args.scene:
        from camp_warp.scene_file import load_scene

        return load_scene(args.scene, robot=robot)
    if args.task is None:
        raise InputError("name a scene: --task TASK [--seed N] (tasks: " + ", ".join(cw.TASKS) + ") or --scene FILE")
    return cw.make_scene(args.task, _seed(args), robot=robot)


def _one_scene(args) -> None:
    from camp_warp.errors import InputError

    if args.scene and args.task is not None:
        raise InputError(f"name one scene: --task {args.task} or --scene {args.scene}, not both")


def _seed(args) -> int:
    return 0 if args.seed is None else args.seed


def _options(args):
    """PlanOptions from --seed and --set key=value pairs."""
    import camp_warp as cw
    from camp_warp.settings import replace_from_strings

    return replace_from_strings(cw.PlanOptions(seed=_seed(args)), args.set or [])


def _check_out(args) -> None:
    """Rejects an --out of an unknown format before anything is planned."""
    from camp_warp import checks
    from camp_warp.errors import InputError
    from camp_warp.export import FORMATS

    out = checks.path("--out", args.out)
    if out.suffix.lower() not in (*FORMATS, ".npy"):
        raise InputError(f"--out {out}: unknown trajectory format {out.suffix or '(no suffix)'!r}; use one of "
                         f"{', '.join((*FORMATS, '.npy'))}")
    if out.is_dir():
        raise InputError(f"--out {out} is a folder; give the trajectory file's name")
    # The file is written after the plan, and missing folders are made then: try the nearest folder that exists now,
    # so that a plan is not thrown away for a place it cannot be saved.
    folder = next(p for p in out.absolute().parents if p.exists())
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise InputError(f"--out {out}: cannot write in {folder}: {e.strerror or e}") from e


def _save(args, result, scene) -> None:
    from camp_warp.export import save_trajectory

    out = Path(args.out)
    if out.suffix.lower() == ".npy":   # through a file object: np.save would add ".npy" to a name ending ".NPY"
        from camp_warp.export import write_atomically

        write_atomically(out, lambda f: np.save(f, result.trajectory), binary=True)
    else:   # over the planned duration (PlanOptions.duration), or the fastest timing with --fastest
        saved = save_trajectory(out, result, scene.robot, duration="fastest" if args.fastest else None, scene=scene)
        print(f"time stamps: {saved.timing}, {saved.duration:.3f} s")
    print(f"trajectory ({result.trajectory.shape[0]} x {result.trajectory.shape[1]}) saved to {out}")


def _print_result(result, wall: float) -> None:
    import camp_warp as cw

    print(f"success: {result.success}" + ("" if result.success else f"  ({result.failure})"))
    print(f"planning time {result.planning_time:.2f} s (wall {wall:.2f} s); stages: "
          + ", ".join(f"{k} {v:.2f} s" for k, v in result.stage_times.items()))
    print("counts: " + ", ".join(f"{k} {v}" for k, v in result.counts.items()))
    if result.success:
        rep = result.report
        q = result.trajectory
        # Eq. (14) divides by the start-goal distance: undefined for a scene whose start is its goal.
        ntl = f"{cw.normalized_trajectory_length(q):.3f}" if np.any(q[-1] != q[0]) else "undefined (start = goal)"
        print(f"exact check ({rep.backend}): {rep.n_checked} configurations, min distance to the environment "
              f"{rep.min_env_distance * 1000:.1f} mm, self {rep.min_self_distance * 1000:.1f} mm; normalised "
              f"trajectory length {ntl}")
        if rep.unchecked_links:
            print(_unchecked(rep))


def _unchecked(rep) -> str:
    return (f"not checked: links {list(rep.unchecked_links)} have no collision geometry (accepted with "
            f"unchecked_links): the verdict says nothing of them")


def _device(args) -> str:
    from camp_warp.device import resolve_device

    device = resolve_device(args.device)
    if device == "cpu" and args.device is None:
        _say(args, "No CUDA GPU visible to Warp: running on the CPU (slower, same results).")
    return device


def _demo(args) -> int:
    import camp_warp as cw

    if args.task not in cw.TASKS:
        raise cw.TaskError(f"unknown task {args.task!r}; the tasks are {cw.TASKS}")
    _check_out(args)
    options = _options(args)
    device = _device(args)
    t0 = time.perf_counter()
    robot = cw.load_robot()
    print(f"{robot} on device {device} (loaded in {time.perf_counter() - t0:.2f} s)")
    print("\n| task | seed | obstacles | start clearance [mm] | goal clearance [mm] | witness clearance [mm] |")
    print("|---|---|---|---|---|---|")
    for task in cw.TASKS:
        scene = cw.make_scene(task, args.seed, robot=robot)
        q = np.stack([scene.q_start, scene.q_goal, scene.witness])
        env = cw.world_distance(scene, q, device=device).min(axis=1) * 1000
        print(f"| {task} | {args.seed} | {len(scene.obstacles)} | {env[0]:.1f} | {env[1]:.1f} | {env[2]:.1f} |")
    scene = cw.make_scene(args.task, args.seed, robot=robot)
    print(f"\nPlanning {args.task} seed {args.seed} with CAMP (paper settings) on {device} ...", flush=True)
    t0 = time.perf_counter()
    result = _with_progress(args, lambda progress: cw.plan(scene, options, device=device, progress=progress))
    _print_result(result, time.perf_counter() - t0)
    if result.success:
        _save(args, result, scene)
    return 0 if result.success else 1


def _plan(args) -> int:
    import camp_warp as cw
    from camp_warp.errors import InputError

    from camp_warp.methods import METHODS

    if args.method not in METHODS:
        raise InputError(f"unknown method {args.method!r}; available: {', '.join(METHODS)}")
    _check_out(args)
    options = _options(args)
    device = _device(args)
    scene = _scene(args)
    _say(args, f"planning {scene} with {args.method} on {device}")
    t0 = time.perf_counter()
    result = _with_progress(args, lambda progress: cw.plan(scene, options, method=args.method, device=device,
                                                           progress=progress))
    _print_result(result, time.perf_counter() - t0)
    if not result.success:
        print(f"camp-warp: planning failed: {result.failure}", file=sys.stderr)
        return 1
    _save(args, result, scene)
    return 0


def _with_progress(args, planning):
    """``planning(progress)``: on a terminal a bar on stderr with the stage (the planner's log lines held back
    meanwhile, as the bar says the same); elsewhere (a log file, a pipe) the log lines; nothing with --quiet."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        return planning(None)
    level = LOG.level
    LOG.setLevel(logging.WARNING)
    try:
        return planning(True)
    finally:
        LOG.setLevel(level)


def _load_any(path: str):
    """The trajectory file's positions (an .npy array), or its ``Trajectory`` with time stamps and the file's own
    joint order (the other formats)."""
    from camp_warp import checks
    from camp_warp.errors import InputError
    from camp_warp.export import load_trajectory

    if checks.path("the trajectory file", path).suffix.lower() == ".npy":
        if not Path(path).is_file():
            raise InputError(f"trajectory file {path} does not exist")
        try:
            q = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:   # not an .npy file, truncated, or pickled objects
            raise InputError(f"trajectory file {path}: not a NumPy array file ({e})") from e
        if not isinstance(q, np.ndarray) or q.dtype.kind not in "fiu":
            raise InputError(f"trajectory file {path}: its array must hold real numbers (T, joints); got "
                             f"{getattr(q, 'dtype', type(q).__name__)}")
        return q
    return load_trajectory(path)


def _scene_and_trajectory(args):
    """The scene named by --task/--seed or --scene, else the one the trajectory file records; and the file's
    trajectory, in the order of the scene robot's joints. A file planned for another scene than the one named is
    used as asked, with a warning; the task's scene a file records is refused where the file was planned on an
    edited copy of it (its scene hash differs)."""
    import camp_warp as cw
    from camp_warp.errors import InputError
    from camp_warp.export import Trajectory, in_robot_order, scene_hash

    _one_scene(args)
    q = _load_any(args.trajectory)
    task, seed, recorded = (getattr(q, k, None) for k in ("task", "seed", "scene_hash"))
    if args.scene is None and args.task is None:
        if task is None:
            raise InputError(f"{args.trajectory} records no scene: name one with --task TASK [--seed N] or "
                             f"--scene FILE")
        if task not in cw.TASKS:
            raise InputError(f"{args.trajectory} was planned for {task!r}, which is not a built-in task: name its "
                             f"scene file with --scene FILE")
        scene = cw.make_scene(task, args.seed if args.seed is not None else seed or 0)
        if recorded is not None and recorded != scene_hash(scene) and args.seed in (None, seed):
            raise InputError(f"{args.trajectory} was planned on another scene than {task} seed {scene.seed} (its "
                             f"obstacles, start, goal or robot limits differ: an edited copy, or a scene file): "
                             f"name that scene with --scene FILE")
    elif args.scene is None and args.seed is None and task == args.task:
        scene = cw.make_scene(task, seed or 0)   # the seed the file records
    else:
        scene = _scene(args)
    if isinstance(q, Trajectory):
        q = in_robot_order(q, scene.robot, args.trajectory)
    if task is not None and (task != scene.task or (seed is not None and seed != scene.seed)):
        _warn(f"{args.trajectory} was planned for {task} seed {seed}; using it with {scene.task} seed {scene.seed} "
              f"as asked")
    elif recorded is not None and recorded != scene_hash(scene):
        _warn(f"{args.trajectory} was planned on another version of {scene.task} seed {scene.seed} (its obstacles, "
              f"start, goal or robot limits differ); using it with the scene given as asked")
    return scene, q


def _validate(args) -> int:
    import camp_warp as cw

    margin = {} if args.margin is None else {"margin": args.margin}
    opts = cw.ValidationOptions(clearance=args.clearance, duration=args.duration, **margin)
    scene, q = _scene_and_trajectory(args)
    rep = cw.validate(scene, q, opts, device=args.device)
    print(f"{'VALID' if rep.success else 'INVALID'}: {args.trajectory} in {scene} ({rep.backend}, "
          f"{rep.n_checked} configurations checked)")
    if rep.collision_free is None:
        print(f"collision free: not checked ({rep.collision_unchecked})")
    else:
        print(f"collision free: {rep.collision_free} (environment {rep.env_collision_free}, self "
              f"{rep.self_collision_free}); min distance {rep.min_distance * 1000:.1f} mm")
    speed = {True: "within", False: "exceeded", None: "not checked (an .npy file has no time stamps: give "
             "--duration)"}[rep.velocity_ok]
    print(f"within limits: {rep.within_limits} (joint limits {rep.joint_limits_ok}, velocity limits {speed}); "
          f"reaches the goal: {rep.reaches_goal}")
    if rep.limit_violation:
        print(f"first limit broken: {rep.limit_violation}")
    if rep.unchecked_links:
        print(_unchecked(rep))
    if rep.first_bad_geoms:
        print(f"first collision: {rep.first_bad_geoms[0]} with {rep.first_bad_geoms[1]} after waypoint "
              f"{rep.first_bad_waypoint}")
    return 0 if rep.success else 1


def _retime(args) -> int:
    import camp_warp as cw
    from camp_warp import checks

    out = checks.path("--out", args.out)
    scene, q = _scene_and_trajectory(args)
    robot = scene.robot
    timed = cw.time_parameterize(getattr(q, "positions", q), robot, args.velocity_limit, args.acceleration_limit,
                                 args.jerk_limit)
    peaks = timed.peaks()
    worst = {k: float((v.max(axis=0) / lim).max()) for k, v, lim in
             (("velocity", peaks["velocity"], timed.velocity_limit),
              ("acceleration", peaks["acceleration"], timed.acceleration_limit))}
    if timed.jerk_limit is not None:
        worst["jerk"] = float((peaks["jerk"].max(axis=0) / timed.jerk_limit).max())
    print(f"timed: {len(timed.time)} waypoints over {timed.duration:.3f} s; peak share of the limits: "
          + ", ".join(f"{k} {v:.3f}" for k, v in worst.items()))
    if not args.no_check:
        # The spline leaves the straight segments between the waypoints: check what the controller will run.
        dense = timed.sample(args.samples)
        rep = cw.validate(scene, dense, device=args.device)
        ok = bool(rep.collision_free) and rep.joint_limits_ok
        print(f"{'VALID' if ok else 'INVALID'}: the timed spline at {args.samples} samples a segment in {scene} "
              f"({rep.n_checked} configurations checked, min distance {rep.min_distance * 1000:.1f} mm, joint limits "
              f"{'kept' if rep.joint_limits_ok else 'broken'})")
        if not ok:
            print(f"not written: {out} (the spline between the waypoints is not collision-free; plan with more "
                  f"waypoints, or --no-check to write it anyway)")
            return 1
    else:
        print("not checked (--no-check): between the waypoints the spline leaves the straight segments that the "
              "plan's exact check densified")
    cw.save_joint_trajectory(out, timed)
    print(f"wrote {out} (trajectory_msgs/JointTrajectory, {len(timed.joint_names)} joints)")
    return 0


def _robot(args) -> int:
    import warnings

    import camp_warp as cw
    from camp_warp import checks
    from camp_warp.assemble import assemble
    from camp_warp.errors import CampError
    from camp_warp.render import render_covers
    from camp_warp.tightness import cover_tightness

    out = checks.path("--out", args.out)
    spec = assemble(args.arm, args.hand, args.mount, args.pos, args.quat, args.prefix)
    out.write_text(spec.to_xml())
    with warnings.catch_warnings(record=True):   # the assumed limits are reported below, once
        warnings.simplefilter("always")
        robot = cw.load_robot(str(out))
    print(f"wrote {out}: arm {list(robot.joint_names[: robot.n_arm])}, hand {list(robot.joint_names[robot.n_arm:])}")
    print(f"covers: {robot.ncapsule} capsules, {robot.npair} self pairs checked"
          + (f", {len(robot.excluded_pairs)} excluded" if robot.excluded_pairs else ""))
    rows = sorted(cover_tightness(robot), key=lambda r: r.bound - r.overshoot)
    print(f"tightness (MuJoCo's distance from the covers' surface to their geoms): {sum(r.within for r in rows)} of "
          f"{len(rows)} geoms within max(3 mm, 10 % of their smallest extent)"
          + "".join(f"; {r.geom} +{1000 * r.overshoot:.1f} mm (bound {1000 * r.bound:.1f})" for r in rows[:3]
                    if not r.within))
    if not args.no_picture:
        picture = checks.path("--picture", args.picture) if args.picture else out.with_suffix(".covers.png")
        try:
            render_covers(robot, picture)
            print(f"covers drawn over the robot: {picture}")
        except CampError as e:   # no OpenGL here: the model is written all the same
            print(f"no picture of the covers: {str(e).splitlines()[0]}")
    for line in robot.assumed_limits:
        print(f"assumed: {line}")
    if robot.assumed_limits:
        print("(state them in the model, or pass velocity_limit= to load_robot)")
    print(f"load it with camp_warp.load_robot({str(out)!r}): the file records the arm and hand joints")
    return 0


def _view(args) -> int:
    import time

    from camp_warp.viewer import PlanViewer

    scene, q = _scene_and_trajectory(args)
    viewer = PlanViewer(scene, getattr(q, "positions", q), host=args.host, port=args.port)
    print(f"viewing {len(viewer.q)} waypoints in {scene} at http://{args.host}:{args.port} (Ctrl-C ends it)",
          flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        viewer.stop()


def _render(args) -> int:
    from camp_warp.device import resolve_device
    from camp_warp.render import plot_traces, render_animation, render_frames

    from camp_warp import checks
    from camp_warp.errors import InputError

    device = resolve_device(args.device)   # the traces' kinematics; the frames are MuJoCo's OpenGL renderer
    out = checks.path("--out", args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; render writes its pictures into a folder: give a folder's name")
    scene, q = _scene_and_trajectory(args)
    q = getattr(q, "positions", q)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--out {out}: cannot make the folder: {e.strerror or e}") from e
    made = [plot_traces(scene, q, out / "traces.png", device=device)]
    if not args.plot_only:
        made += render_frames(scene, q, out, n_frames=args.frames, width=args.width, height=args.height)
        if args.gif:
            made.append(render_animation(scene, q, out / "trajectory.gif"))
    for p in made:
        print(p)
    return 0


BENCHMARKS = ("table1_cooperation", "table2_planners", "table3_ablation", "throughput", "camp_tasks",
              "distance_throughput", "validation_throughput")


def _bench(args) -> int:
    from camp_warp.errors import InputError

    root = Path(__file__).resolve().parent.parent / "benchmarks"
    script = root / f"{args.name}.py"
    if not script.is_file():
        raise InputError(f"benchmark {args.name!r} not found under {root} (the benchmarks live in the source "
                         f"checkout; available: {', '.join(BENCHMARKS)})")
    # The script dies with this process, whatever kills it (a benchmark left behind would keep planning).
    child = subprocess.Popen([sys.executable, str(script), *args.rest], preexec_fn=_die_with_parent)
    while True:
        try:
            return child.wait()
        except KeyboardInterrupt:   # the terminal sent it to the script too: it stops and says so itself
            continue


def _die_with_parent() -> None:
    """In a child before it runs: SIGKILL when this (its parent) process ends (Linux; elsewhere nothing)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


_FASTEST = ("time the saved trajectory as fast as its velocity limits allow (some joint at its limit) instead of "
            "over the planned PlanOptions.duration; the file records which")


class _StderrLines(logging.Handler):
    def emit(self, record):
        print(f"[camp-warp] {record.getMessage()}", file=sys.stderr, flush=True)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="camp-warp", description="Cooperative arm-hand motion planning (CAMP).")
    sub = parser.add_subparsers(dest="command")

    def common(p, scene=True, plans=False):
        if scene:
            p.add_argument("--task", default=None, help="a built-in task (see `camp-warp demo`)")
            p.add_argument("--seed", type=int, default=None,
                           help="scene seed (default 0" + ("; also the planner's seed)" if plans else
                                                           ", or the seed the trajectory file records)"))
            p.add_argument("--scene", default=None, help="a scene file (.toml or .json) instead of --task")
        p.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: GPU if present)")
        p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")

    demo = sub.add_parser("demo", help="the six task scenes, then a CAMP plan of one of them")
    demo.add_argument("--task", default="wall_traversal", help="the task to plan (default: wall_traversal)")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="camp_warp_demo_trajectory.npy", help="where to save the trajectory")
    demo.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a PlanOptions field")
    demo.add_argument("--fastest", action="store_true", help=_FASTEST)
    common(demo, scene=False)

    plan = sub.add_parser("plan", help="plan one scene and save the trajectory")
    common(plan, plans=True)
    plan.add_argument("--method", default="camp",
                      help="camp (default), or a baseline: rrt_connect, a_then_h, p_then_a_then_h, chomp, astar_chomp")
    plan.add_argument("--out", default="trajectory.npz", help="output file: .npz, .csv, .json or .npy")
    plan.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="override a PlanOptions field, e.g. --set n_guides=4 (repeatable)")
    plan.add_argument("--fastest", action="store_true", help=_FASTEST)

    val = sub.add_parser("validate", help="check a trajectory file against a scene with MuJoCo's exact collision")
    val.add_argument("trajectory", help="a .npz, .csv, .json or .npy trajectory")
    common(val)
    val.add_argument("--clearance", type=float, default=0.0, help="required clearance [m] (default 0)")
    val.add_argument("--margin", type=float, default=None,
                     help="distances up to this [m] are measured exactly; must exceed --clearance (default 0.02)")
    val.add_argument("--duration", type=float, default=None,
                     help="check the velocity limits with the waypoints spread evenly over this many seconds "
                          "(default: the file's time stamps; an .npy file has none)")

    ret = sub.add_parser("retime", help="time a trajectory within velocity and acceleration limits and write it as a "
                                        "ROS 2 JointTrajectory (YAML or JSON)")
    ret.add_argument("trajectory", help="a .npz, .csv, .json or .npy trajectory (e.g. from camp-warp plan)")
    common(ret)
    ret.add_argument("--out", default="trajectory.yaml", help="output file: .yaml, .yml or .json")
    ret.add_argument("--velocity-limit", type=float, default=None,
                     help="one limit for every joint [rad/s] (default: the robot's)")
    ret.add_argument("--acceleration-limit", type=float, default=None,
                     help="one limit for every joint [rad/s^2] (default: the model's camp_acceleration_limit)")
    ret.add_argument("--jerk-limit", type=float, default=None, help="one limit for every joint [rad/s^3]")
    ret.add_argument("--samples", type=int, default=8, help="spline samples a segment for the check (default 8)")
    ret.add_argument("--no-check", action="store_true", help="write without checking the spline against the scene")

    ren = sub.add_parser("render", help="PNG frames, a GIF and a trace plot of a trajectory")
    ren.add_argument("trajectory", help="a .npz, .csv, .json or .npy trajectory")
    common(ren)
    ren.add_argument("--out", default="render", help="output folder (default: render)")
    ren.add_argument("--frames", type=int, default=8)
    ren.add_argument("--width", type=int, default=640)
    ren.add_argument("--height", type=int, default=480)
    ren.add_argument("--gif", action="store_true", help="also an animated GIF")
    ren.add_argument("--plot-only", action="store_true", help="only the matplotlib trace plot (no OpenGL)")

    view = sub.add_parser("view", help="the plan in a web page: the scene, the robot on a slider, ghosts, traces",
                          description="Serves a page (viser) with the scene's obstacles, the robot at the waypoint a "
                                      "slider picks (a play box runs through them), the start and goal as ghosts and "
                                      "the fingertips' traces; open the address it prints. Needs the [viewer] extra.")
    view.add_argument("trajectory", help="a .npz, .csv, .json or .npy trajectory")
    common(view)
    view.add_argument("--host", default="127.0.0.1", help="the address to serve on (default 127.0.0.1)")
    view.add_argument("--port", type=int, default=8080, help="the port (default 8080)")

    rob = sub.add_parser("robot", help="mount a hand on an arm (MJCF or URDF) and write one robot model",
                         description="Reads ARM and HAND (MJCF or URDF; package:// mesh paths resolved through "
                                     "ROS_PACKAGE_PATH or the folders above the file), deletes the visual geoms, "
                                     "puts the hand's base at --pos/--quat in the frame of --mount, and writes one "
                                     "MJCF that records which joints are the arm's and which the hand's, so that "
                                     "load_robot(OUT) needs no joint lists. Reports the joints, the limits it had to "
                                     "assume, the capsule covers, their tightness and the self pairs, and draws the "
                                     "covers over the robot (a PNG).")
    rob.add_argument("arm", help="the arm's MJCF or URDF")
    rob.add_argument("hand", help="the hand's MJCF or URDF")
    rob.add_argument("--mount", default=None, help="the arm's site or body the hand goes on (default: its last body)")
    rob.add_argument("--pos", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("X", "Y", "Z"),
                     help="the hand's base in the mount's frame [m] (default 0 0 0)")
    rob.add_argument("--quat", type=float, nargs=4, default=[1.0, 0.0, 0.0, 0.0], metavar=("W", "X", "Y", "Z"),
                     help="the hand's orientation in the mount's frame (default 1 0 0 0)")
    rob.add_argument("--prefix", default="hand/", help="put before the hand's names (default hand/)")
    rob.add_argument("--out", default="robot.xml", help="the MJCF to write (default robot.xml)")
    rob.add_argument("--picture", default=None,
                     help="a PNG of the capsule covers over the robot (default: OUT's name with .covers.png)")
    rob.add_argument("--no-picture", action="store_true", help="no picture of the covers")
    rob.add_argument("--quiet", action="store_true", help="no progress lines on stderr")

    bench = sub.add_parser("bench", help="run a benchmark script: camp-warp bench NAME [its arguments]",
                           description="Runs benchmarks/NAME.py with the arguments that follow NAME; the table "
                                       "scripts take --trials, --tasks, --methods and --device (see "
                                       "`camp-warp bench NAME --help`).")
    bench.add_argument("name", choices=BENCHMARKS)
    bench.add_argument("rest", nargs=argparse.REMAINDER,
                       help="arguments passed to the script, e.g. --trials 2 --device cpu (see its --help)")
    return parser


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["demo"])
    if not getattr(args, "quiet", False) and not LOG.handlers:
        LOG.addHandler(_StderrLines())
        LOG.setLevel(logging.INFO)
    run = {"demo": _demo, "plan": _plan, "validate": _validate, "retime": _retime, "render": _render,
           "robot": _robot, "view": _view, "bench": _bench}[args.command]
    from camp_warp.errors import CampError

    try:
        return run(args)
    except CampError as e:   # a CampError's message is meant for the user
        print(f"camp-warp: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted("camp-warp")


def run_script(main) -> int:
    """Runs a benchmark script's ``main()`` as ``camp-warp`` runs a command: bad input (a ``CampError``)
    is a one-line message on stderr and exit code 2, not a traceback."""
    from camp_warp.errors import CampError

    try:
        code = main()
    except CampError as e:
        print(f"{Path(sys.argv[0]).name}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return interrupted(Path(sys.argv[0]).name)
    return code if isinstance(code, int) else 0


def interrupted(name: str) -> int:
    """After Ctrl-C: the worker processes stopped at once, one line, the shell's exit code for SIGINT (130)."""
    from camp_warp import workers

    workers.shutdown(kill=True)
    print(f"{name}: interrupted", file=sys.stderr)
    return 130


if __name__ == "__main__":
    sys.exit(main())
