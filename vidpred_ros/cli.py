"""`vidpred <verb>`: one thin function per verb, calling the library.

Bad input raised as ``InputError`` is printed as one line on stderr with exit
code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

from vidpred_ros.errors import InputError
from vidpred_ros.model.config import KINDS, PRESETS


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        if isinstance(value, float):
            value = f"{value:.4g}"
        print(f"{key:>22}: {value}")


def cmd_info(args: argparse.Namespace) -> None:
    from vidpred_ros.model.config import ModelConfig
    from vidpred_ros.model.flops import model_info
    from vidpred_ros.model.network import build_model

    info = model_info(build_model(ModelConfig.for_name(args.model, args.preset)))
    if not args.json:
        info.pop("macs_by_layer")
    _print(info, args.json)


def cmd_bench(args: argparse.Namespace) -> None:
    from vidpred_ros.model.bench import run_benchmark

    _print(run_benchmark(args.model, args.preset, args.candidates, args.horizon, args.device,
                         warmup=args.warmup, repeats=args.repeats, bf16=args.bf16,
                         compare_independent=not args.no_independent), args.json)


def cmd_demo(args: argparse.Namespace) -> None:
    from vidpred_ros.demo import run_demo

    result = run_demo(args.out, bag=args.bag, checkpoint=args.checkpoint, simulate_pushes=args.simulate,
                      horizon=args.horizon, seed=args.seed, progress=not args.json)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(result.pop("table"))
    _print(result, False)


def cmd_plan_demo(args: argparse.Namespace) -> None:
    import dataclasses

    from vidpred_ros.plan_demo import PlanDemoOptions, plan_demo_table, run_plan_demo

    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(PlanDemoOptions) if hasattr(args, f.name)}
    if "policies" in given:
        given["policies"] = tuple(given["policies"].split(","))
    summary = run_plan_demo(args.out, args.checkpoint, PlanDemoOptions(**given), device=args.device,
                            progress=not args.json)
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(plan_demo_table(summary))
    print(f"GIF (first trial; columns {', '.join(summary['gif_columns'])}): {summary['gif']}")


def cmd_bench_plan(args: argparse.Namespace) -> None:
    from vidpred_ros.model.checkpoint import load_model
    from vidpred_ros.model.config import ModelConfig
    from vidpred_ros.model.network import build_model
    from vidpred_ros.plan_demo import DEFAULT_MODEL, benchmark_planning

    # A preset other than the shipped checkpoint's is timed with fresh weights: speed does not need training.
    model = build_model(ModelConfig.for_name(args.model, args.preset)) if args.preset \
        else load_model(args.checkpoint or DEFAULT_MODEL)
    try:
        plans = [tuple(int(v) for v in text.split("x")) for text in args.plans.split(",")]
        samples = [int(v) for v in args.samples.split(",")]
    except ValueError:
        raise InputError(f"--plans must look like 4x2,5x3 and --samples like 100,200; got {args.plans!r}, "
                         f"{args.samples!r}") from None
    _print(benchmark_planning(model, samples, plans, args.iterations, args.device, args.repeats, args.chunk_size),
           True)


def cmd_simulate(args: argparse.Namespace) -> None:
    from vidpred_ros.sim.record import parse_image_size, simulate

    _print(simulate(args.out, args.pushes, objects=args.objects, seed=args.seed, storage=args.storage,
                    workers=args.workers, image_size=parse_image_size(args.image_size),
                    num_objects=args.num_objects, pushes_per_scene=args.pushes_per_scene,
                    progress=not args.quiet, compress=args.compress), args.json)


def _conversion_options(args: argparse.Namespace):
    from vidpred_ros.data.bags import ConversionOptions
    from vidpred_ros.messages import Topics

    topics = Topics(image=args.camera_topic, pose=args.state_topic, command=args.action_topic,
                    events=args.event_topic)
    return ConversionOptions(topics=topics, image_size=args.image_size, rate_hz=args.rate,
                             tolerance_s=args.tolerance, segment=args.segment, gap_s=args.gap,
                             window=args.window, min_frames=args.min_frames)


def _print_conversion(result: dict[str, Any], as_json: bool) -> int:
    if not as_json:
        result = {k: v for k, v in result.items() if k != "reports"}
    _print(result, as_json)
    for source, error in result["failed"].items():
        print(f"failed: {error}", file=sys.stderr)
    return 1 if result["failed"] else 0


def cmd_bag2shards(args: argparse.Namespace) -> int:
    from vidpred_ros.data.convert import convert_all

    return _print_conversion(convert_all(args.bags, args.out, _conversion_options(args), workers=args.workers,
                                         keep_going=args.keep_going, progress=not args.quiet), args.json)


def cmd_import_tfrecord(args: argparse.Namespace) -> int:
    from vidpred_ros.data.bags import ConversionOptions
    from vidpred_ros.data.convert import convert_all

    return _print_conversion(convert_all(args.files, args.out, ConversionOptions(image_size=args.image_size),
                                         workers=args.workers, keep_going=args.keep_going,
                                         progress=not args.quiet, kind=args.format), args.json)


def cmd_verify(args: argparse.Namespace) -> int:
    from vidpred_ros.data.shards import load_manifest, verify

    problems = verify(args.dir)
    manifest = load_manifest(args.dir)
    files = sum(len(s["files"]) for s in manifest["shards"].values())
    _print({"dir": str(args.dir), "files_checked": files, "episodes": len(manifest["episodes"]),
            "frames": manifest["frames"], "ok": not problems, "problems": problems}, args.json)
    return 1 if problems else 0


def cmd_bench_loader(args: argparse.Namespace) -> None:
    from vidpred_ros.data.dataset import benchmark_loader

    _print(benchmark_loader(args.dir, args.sequence_length, args.batch_size, args.workers, args.in_memory,
                            args.batches), args.json)


def cmd_train(args: argparse.Namespace) -> int:
    from vidpred_ros.train.config import TrainConfig
    from vidpred_ros.train.loop import TrainingError, train

    overrides = list(args.overrides)
    overrides += [f"data={args.data}"] if args.data else []
    overrides += [f"out={args.out}"] if args.out else []
    config = TrainConfig.load(args.config, overrides)
    try:
        result = train(config, resume=args.resume, progress=not args.quiet)
    except TrainingError as error:
        print(f"vidpred train: {error}", file=sys.stderr)
        return 3
    if int(__import__("os").environ.get("RANK", "0")) == 0:
        _print(result, args.json)
    return 0


def cmd_eval(args: argparse.Namespace) -> None:
    from vidpred_ros.train.evaluate import evaluate, metrics_table, plot_metrics

    results = evaluate(args.checkpoint, args.data, horizon=args.horizon, device=args.device)
    if args.plot:
        plot_metrics(results, args.plot)
        results["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(metrics_table(results))


def cmd_predict(args: argparse.Namespace) -> None:
    from vidpred_ros.data.bags import ConversionOptions, read_episodes
    from vidpred_ros.data.shards import load_episode
    from vidpred_ros.model.checkpoint import load_model
    from vidpred_ros.train.pictures import predict_sequences, write_video

    model = load_model(args.checkpoint)
    if (args.data is None) == (args.bag is None):
        raise InputError("give either --data DIR --episode K or --bag BAG")
    if args.bag is not None:
        episodes, _ = read_episodes(args.bag, ConversionOptions(image_size=model.config.image_size))
        if not 0 <= args.episode < len(episodes):
            raise InputError(f"--episode {args.episode} is out of range: {args.bag} has {len(episodes)} pushes")
        episode = episodes[args.episode]
    else:
        episode = load_episode(args.data, args.episode)
    action_sets = args.actions.split(",")
    rows, _ = predict_sequences(model, episode.images, episode.states, episode.actions, action_sets, args.horizon)
    write_video(args.out, rows)
    _print({"out": str(args.out), "columns": ["ground truth", *action_sets, "background mask", "top mask"][:len(rows)],
            "horizon": args.horizon}, args.json)


def cmd_claims(args: argparse.Namespace) -> None:
    from vidpred_ros.train.claims import run_claims, claims_table
    from vidpred_ros.train.config import TrainConfig

    base = TrainConfig.load(args.config, list(args.overrides))
    summary = run_claims(args.train, args.test, args.out, base, models=args.models.split(","),
                         horizon=args.horizon, progress=not args.quiet)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(claims_table(summary))


def _positive(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vidpred", description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True)

    def verb(name: str, handler: Callable[[argparse.Namespace], None], help_text: str) -> argparse.ArgumentParser:
        sub = verbs.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(handler=handler)
        sub.add_argument("--json", action="store_true", help="print JSON")
        return sub

    def model_args(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("--model", default="cdna",
                         help=f"one of {list(KINDS)}, optionally with suffixes -noskip, -noaction, "
                              "-faithful, -gen/-nogen (e.g. dna-noaction)")
        sub.add_argument("--preset", default="paper", choices=sorted(PRESETS))

    info = verb("info", cmd_info, "parameters and analytic FLOPs per predicted frame")
    model_args(info)

    bench = verb("bench", cmd_bench, "time batched rollouts against this machine's dense conv speed")
    model_args(bench)
    bench.add_argument("--candidates", type=_positive, default=32)
    bench.add_argument("--horizon", type=_positive, default=10)
    bench.add_argument("--device", default="cpu")
    bench.add_argument("--warmup", type=int, default=1)
    bench.add_argument("--repeats", type=_positive, default=3)
    bench.add_argument("--bf16", action="store_true", help="bf16 autocast")
    bench.add_argument("--no-independent", action="store_true",
                       help="skip timing the same candidates with unshared contexts and as separate calls")

    sim = verb("simulate", cmd_simulate, "simulate pushes in PyBullet and record them as a rosbag2")
    sim.add_argument("--out", type=Path, required=True, help="bag folder to create")
    sim.add_argument("--pushes", type=_positive, required=True)
    sim.add_argument("--objects", choices=["seen", "novel"], default="seen")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    sim.add_argument("--workers", type=_positive, default=1)
    sim.add_argument("--image-size", default="160x128", help="camera resolution WIDTHxHEIGHT (640x512 works)")
    sim.add_argument("--num-objects", type=_positive, default=6, help="objects in the bin")
    sim.add_argument("--pushes-per-scene", type=_positive, default=5,
                     help="motions before the bin is refilled with new objects")
    sim.add_argument("--compress", action="store_true", help="zstd compression (mcap chunks / sqlite3 messages)")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")

    convert = verb("bag2shards", cmd_bag2shards, "convert recorded pushes (rosbag2) into training shards")
    convert.add_argument("bags", nargs="+", type=Path, help="rosbag2 folders or bare .mcap/.db3 files")
    convert.add_argument("--out", type=Path, required=True, help="shard folder (created or resumed)")
    convert.add_argument("--workers", type=_positive, default=1)
    convert.add_argument("--image-size", type=_positive, default=64)
    convert.add_argument("--camera-topic", default="/camera/image_raw")
    convert.add_argument("--state-topic", default="/gripper/pose", help="measured gripper PoseStamped")
    convert.add_argument("--action-topic", default="/gripper/commanded_pose", help="commanded gripper PoseStamped")
    convert.add_argument("--event-topic", default="/push/event", help="push boundaries (std_msgs/String)")
    convert.add_argument("--segment", choices=["events", "gaps", "window"], default="events")
    convert.add_argument("--rate", type=float, default=10.0, help="training rate in Hz")
    convert.add_argument("--tolerance", type=float, default=0.03, help="max sync error in seconds")
    convert.add_argument("--gap", type=float, default=0.25, help="--segment gaps: seconds between pushes")
    convert.add_argument("--window", type=_positive, default=30, help="--segment window: frames per episode")
    convert.add_argument("--min-frames", type=_positive, default=10, help="drop shorter episodes")
    convert.add_argument("--keep-going", action="store_true", help="convert the other bags when one fails")
    convert.add_argument("--quiet", action="store_true", help="no progress bar")

    tfr = verb("import-tfrecord", cmd_import_tfrecord, "import the push or BAIR TFRecord datasets into shards")
    tfr.add_argument("files", nargs="+", type=Path)
    tfr.add_argument("--format", choices=["push", "bair"], required=True)
    tfr.add_argument("--out", type=Path, required=True)
    tfr.add_argument("--workers", type=_positive, default=1)
    tfr.add_argument("--image-size", type=_positive, default=64)
    tfr.add_argument("--keep-going", action="store_true")
    tfr.add_argument("--quiet", action="store_true")

    check = verb("verify", cmd_verify, "check every file of a shard folder against its manifest")
    check.add_argument("dir", type=Path)

    loader = verb("bench-loader", cmd_bench_loader, "samples/s of the training data loader over shards")
    loader.add_argument("dir", type=Path)
    loader.add_argument("--sequence-length", type=_positive, default=10)
    loader.add_argument("--batch-size", type=_positive, default=32)
    loader.add_argument("--workers", type=int, default=0)
    loader.add_argument("--in-memory", action="store_true")
    loader.add_argument("--batches", type=_positive, default=50)

    trainer = verb("train", cmd_train, "train a model on shards (paper defaults; torchrun for several GPUs)")
    trainer.add_argument("--config", type=Path, default=None, help="config/train/NAME.yaml")
    trainer.add_argument("--data", default=None, help="shard folder")
    trainer.add_argument("--out", default=None, help="run folder (checkpoints, TensorBoard)")
    trainer.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint")
    trainer.add_argument("--quiet", action="store_true")
    trainer.add_argument("overrides", nargs="*", metavar="key=value", help="override config settings")

    ev = verb("eval", cmd_eval, "per-step PSNR/SSIM of a model and copy-last-frame, seen and novel objects")
    ev.add_argument("--checkpoint", type=Path, required=True)
    ev.add_argument("--data", type=Path, nargs="+", required=True, help="shard folder(s) of test episodes")
    ev.add_argument("--horizon", type=_positive, default=18)
    ev.add_argument("--device", default="cpu")
    ev.add_argument("--plot", type=Path, default=None, help="write the curves to this PNG")

    pr = verb("predict", cmd_predict, "ground truth, counterfactual predictions and masks as GIF/MP4")
    pr.add_argument("--checkpoint", type=Path, required=True)
    pr.add_argument("--data", type=Path, default=None, help="shard folder (with --episode)")
    pr.add_argument("--bag", type=Path, default=None, help="or a rosbag2 (with --episode: which push)")
    pr.add_argument("--episode", type=int, default=0)
    pr.add_argument("--actions", default="recorded,zero,scale:1.5", help="comma-separated action sets")
    pr.add_argument("--horizon", type=_positive, default=10)
    pr.add_argument("--out", type=Path, required=True, help="FILE.gif or FILE.mp4")

    claims = verb("claims", cmd_claims, "train CDNA, DNA, STP, raw and diff alike; compare on seen/novel objects")
    claims.add_argument("--train", type=Path, required=True, help="shards of seen-object training pushes")
    claims.add_argument("--test", type=Path, nargs="+", required=True, help="shards of seen and novel test pushes")
    claims.add_argument("--out", type=Path, default=Path("runs/claims"))
    claims.add_argument("--config", type=Path, default=Path(__file__).resolve().parents[1] / "config" / "train" /
                        "cdna-small-cpu.yaml", help="shared settings (the model is set per run)")
    claims.add_argument("--models", default="cdna,dna,stp,raw,diff")
    claims.add_argument("--horizon", type=_positive, default=10)
    claims.add_argument("--quiet", action="store_true")
    claims.add_argument("overrides", nargs="*", metavar="key=value")

    demo = verb("demo", cmd_demo, "end to end: novel pushes -> shards -> shipped model -> metrics and GIF")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="folder for the GIF, plot and metrics")
    demo.add_argument("--bag", type=Path, default=None,
                      help="rosbag2 of pushes (default: the shipped novel-object sample)")
    demo.add_argument("--simulate", type=int, default=0, metavar="N",
                      help="simulate N fresh novel-object pushes instead of using the sample bag")
    demo.add_argument("--checkpoint", type=Path, default=None, help="model (default: the shipped one)")
    demo.add_argument("--horizon", type=_positive, default=10)
    demo.add_argument("--seed", type=int, default=0)

    bench_plan = verb("bench-plan", cmd_bench_plan,
                      "seconds per CEM replanning step with the designated-pixel cost (JSON)")
    bench_plan.add_argument("--checkpoint", type=Path, default=None, help="model (default: the shipped one)")
    bench_plan.add_argument("--model", default="cdna", help="with --preset: time fresh weights of this model")
    bench_plan.add_argument("--preset", choices=sorted(PRESETS), default=None,
                            help="time a fresh model of this preset instead of a checkpoint")
    bench_plan.add_argument("--samples", default="100,200,400", help="CEM samples per iteration, comma-separated")
    bench_plan.add_argument("--plans", default="4x2,5x3", help="distinct actions x action repeat, comma-separated")
    bench_plan.add_argument("--iterations", type=_positive, default=3)
    bench_plan.add_argument("--repeats", type=_positive, default=3)
    bench_plan.add_argument("--chunk-size", type=_positive, default=64, help="candidates imagined at once")
    bench_plan.add_argument("--device", default="cpu")

    plan = verb("plan-demo", cmd_plan_demo,
                "closed-loop visual MPC in the simulator: push objects to goal pixels, against baselines")
    plan.add_argument("--out", type=Path, default=Path("out/plan_demo"), help="folder for summary.json and the GIF")
    plan.add_argument("--checkpoint", type=Path, default=None, help="model (default: the shipped one)")
    plan.add_argument("--device", default="cpu")
    # Unset options keep PlanDemoOptions' defaults (4 trials of 30 steps, CEM 100 x 3, 4 actions x 2, replan every 2).
    option = lambda flag, kind, text: plan.add_argument(flag, type=kind, default=argparse.SUPPRESS, help=text)  # noqa: E731
    option("--trials", _positive, "trials (scene seeds) per policy")
    option("--steps", _positive, "10 Hz control steps per trial")
    option("--seed", int, "first scene seed; seeds without a clean set-up are skipped")
    option("--objects", str, "seen or novel object set")
    option("--samples", _positive, "CEM samples per iteration")
    option("--iterations", _positive, "CEM iterations")
    option("--elites", _positive, "CEM elites")
    option("--distinct-actions", _positive, "distinct actions per plan")
    option("--action-repeat", _positive, "steps each distinct action is held")
    option("--execute-steps", _positive, "steps executed before replanning")
    option("--policies", str, "comma-separated, of cem, random, none, scripted")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args) or 0
    except InputError as error:
        print(f"vidpred {args.verb}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
