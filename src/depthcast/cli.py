"""``python -m depthcast <command>``: one command per kind of DVC stage, kept thin."""

from __future__ import annotations

import argparse
import errno
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

from depthcast import layout
from depthcast.config import DATASETS, DEFAULT_PARAMS, PRESETS, ConfigError, dump_params, load_params, preset
from depthcast.errors import UserError
from depthcast.io import atomic_write, atomic_write_json, atomic_write_text
from depthcast.runtime import apply as apply_runtime
from depthcast.stage_resume import prepare_from_dvc
from depthcast.stage_times import record_from_dvc


def _params(args) -> int:
    text = dump_params(preset(args.preset))
    if args.output == "-":
        sys.stdout.write(text)
    else:
        atomic_write_text(args.output, text)
        print(f"wrote {args.output} (preset {args.preset})", file=sys.stderr)
    return 0


def _validate(args) -> int:
    p = load_params(args.params)
    print(f"{args.params}: valid (preset {p.preset})")
    return 0


def _background(args) -> int:
    from depthcast.experiments import background

    p = load_params(args.params)
    background.run(p.eval, p.background)
    print(f"wrote {background.OUT}")
    return 0


def _notebook(args) -> int:
    from depthcast.report import notebooks

    parameters = {}
    if "params_path" in notebooks.declared_parameters(args.name):  # a notebook that reads params.yaml
        load_params(args.params)  # fails on bad params before a kernel starts
        parameters["params_path"] = str(args.params)
    for path in notebooks.execute(args.name, parameters=parameters):
        print(f"wrote {path}")
    return 0


def _claims(args) -> int:
    from depthcast.claims import evaluate_all

    ledger = evaluate_all(args.results)
    out = atomic_write_json(args.output, ledger, ensure_ascii=False)
    counts: dict[str, int] = {}
    for c in ledger.values():
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    print(f"wrote {out}: " + ", ".join(f"{n} {v}" for v, n in sorted(counts.items())))
    return 0


def _prepare(args) -> int:
    from depthcast.data.prepare import prepare

    p = load_params(args.params)
    print(f"wrote {prepare(args.dataset, p)}")
    return 0


def _bench(args) -> int:
    from depthcast import bench

    p = load_params(args.params)
    path = bench.run(args.name, p.bench, benchmarks_dir=Path(args.dir))
    print(f"wrote {path}")
    return 0


def _train(args) -> int:
    import importlib

    p = load_params(args.params)
    module = importlib.import_module(f"depthcast.experiments.{args.chapter}")
    known = getattr(module, "MODELS", None)   # chapters 5 and 6 check their variants themselves
    if known is not None and args.model not in known:
        raise UserError(f"unknown {args.chapter} model {args.model!r}; choose one of {', '.join(known)}")
    if args.seed is not None:   # a replicate of the model under another seed (ch4.replicates)
        if args.run_dir is None:
            raise UserError(f"--seed {args.seed}: name the replicate's --run-dir ({module.RUNS / args.model} "
                            f"is the run under params' seed)")
        if not 0 <= args.seed < 2**63:
            raise UserError(f"--seed {args.seed}: a seed is an integer in [0, 2**63)")
        p = p.model_copy(update={"seed": args.seed})
    run_dir = {} if args.run_dir is None else {"run_dir": args.run_dir}
    check_writable(args.run_dir.parent if args.run_dir else module.RUNS)   # found now, not at the first checkpoint
    metrics = module.train(p, args.model, **run_dir)
    print(f"{args.chapter}/{args.model}: {metrics['steps']} steps, final loss {metrics['final_loss']:.4g}"
          + (f" (seed {p.seed}, {args.run_dir})" if run_dir else ""))
    return 0


def _ch4_segmenter(args) -> int:
    from depthcast.experiments import ch4_segmenter

    p = load_params(args.params)
    section = dict(p.ch4.instance.segmenter, kitti_root=str(p.data.root("kitti")), seed=p.seed)
    quality = ch4_segmenter.train(section, p.runtime)
    out = layout.result_dir("ch4", "segmenter") / ch4_segmenter.QUALITY_NAME   # the small copy kept in git
    atomic_write_json(out, quality)
    fmt = lambda x: "n/a" if x is None else f"{x:.3f}"  # noqa: E731  (None: no such instance in the test images)
    per_class = ", ".join(f"{c} {fmt(q['ap50'])}" for c, q in quality["per_class"].items())
    print(f"segmenter: mask AP@0.5 {per_class}; PQ {fmt(quality['pq'])}; wrote {out}")
    return 0


def _ch4_object_poses(args) -> int:
    from depthcast.evaluation import object_poses

    p = load_params(args.params)
    summary = object_poses.evaluate(args.model, p)
    print(f"ch4/{args.model}: {summary}")
    return 0


def _ch4_diagnose(args) -> int:
    from depthcast.evaluation import instance_diagnosis

    p = load_params(args.params)
    summary = instance_diagnosis.diagnose(args.model, p)
    print(f"ch4 diagnosis/{args.model}: {summary}")
    return 0


def _ch5_pose(args) -> int:
    from depthcast.data.odometry_frames import OdometryFrames
    from depthcast.evaluation import odometry
    from depthcast.experiments import ch5

    p = load_params(args.params)
    cfg = p.ch5.pose
    if args.step == "train":
        for name in args.models:
            metrics = ch5.train_pose(p, name)
            print(f"ch5/pose_{name}: {metrics['steps']} steps, final loss {metrics['final_loss']:.4g}")
        return 0
    frames = OdometryFrames(p.data.root("kitti_odometry"), p.data.height, p.data.width)
    for name in args.models:   # one process for every model: each takes seconds, a Python start as long
        if name == "mean_odometry":
            step, meta = odometry.mean_step_predictor(frames, cfg.train_sequences, cfg.horizon)
        else:
            step, meta = ch5.pose_step_predictor(p, name, frames), {}
        result = odometry.evaluate_pose(step, frames, cfg.test_sequences, p.ch5.context, cfg.horizon, name=name,
                                        meta=meta)
        ates = ", ".join(f"{s} {r['ate_mean']:.4f} ± {r['ate_std']:.4f}" for s, r in result["sequences"].items())
        print(f"ch5/pose {name}: ATE {ates}; translation cosine {result['translation_cosine']['mean']:.3f}")
    return 0


def _ch5_diagnose(args) -> int:
    from depthcast.experiments import ch5_diagnosis

    p = load_params(args.params)
    for name in args.models:
        out = ch5_diagnosis.diagnose(p, name)
        print(f"ch5/{name}: AbsRel with a still context {out['abs_rel']['still_context']:.4f}, scored against "
              f"the GT of t {out['abs_rel']['scored_at_t']:.4f}; forecast translation cosine "
              f"{out['translation_cosine']['mean']:.3f}, rotation error {out['rotation_error_deg']['mean']:.2f} deg")
    return 0


def _ch5_references(args) -> int:
    from depthcast.experiments.ch5_references import evaluate_references

    for name, result in evaluate_references(load_params(args.params)).items():
        print(f"ch5/{name}: AbsRel all {result['all']['abs_rel']:.4f} ({result['_meta']['n_images']} images, "
              f"GT of t+{result['_meta']['target_offset']})")
    return 0


def _ch6_evaluate(args) -> int:
    from depthcast.experiments import ch6_evaluation

    for target, result in ch6_evaluation.evaluate_variant(load_params(args.params), args.model).items():
        print(f"ch6/{args.model}: D(t+{target}) AbsRel {result['all']['abs_rel']:.4f} "
              f"({result['_meta']['n_images']} images); wrote results/ch6/metrics/{args.model}/t{target}.json")
    return 0


def _ch6_generalise(args) -> int:
    from depthcast.experiments import ch6_generalisation

    for model, sets in ch6_generalisation.run(load_params(args.params)).items():
        print(f"ch6 generalisation, {model}: AbsRel " + ", ".join(f"{s} {m['abs_rel']:.4f}" for s, m in sets.items()))
    print("wrote results/ch6/metrics/generalisation/*.json and results/ch6/per_image/generalisation/")
    return 0


def _pretrain(args) -> int:
    from depthcast.experiments import pretrain

    p = load_params(args.params)
    metrics = pretrain.train(p)
    print(f"wrote {pretrain.encoder_weights_path(p.pretrain.encoder)} ({metrics['steps']} steps)")
    return 0


def _evaluate(args) -> int:
    from depthcast.evaluation.depth import as_forecast, evaluate
    from depthcast.models.registry import load_depth_model

    p = load_params(args.params)
    paths = layout.evaluation_paths(args.chapter, args.model, args.results)
    check_writable(*(path.parent for path in paths.values()))
    model = as_forecast(load_depth_model(args.family, args.run_dir, p), args.target_offset)
    result = evaluate(model, p, chapter=args.chapter, name=args.model, results=args.results)
    fmt = lambda row: "null" if row is None else f"{row['abs_rel']:.4f}"  # noqa: E731
    print(f"{args.chapter}/{args.model}: AbsRel all {fmt(result['all'])}, static {fmt(result['static'])}, "
          f"dynamic {fmt(result['dynamic'])}, per-category mean {fmt(result['per_category_mean'])} "
          f"({result['_meta']['n_images']} images)")
    for note in result["_meta"]["notes"]:
        print(f"note: {note}")
    for path in paths.values():
        print(f"wrote {path}")
    return 0


def _reference(args) -> int:
    from depthcast.evaluation.references import fit_reference

    p = load_params(args.params)
    print(f"wrote {fit_reference(args.name, p, args.run_dir)}")
    return 0


def _ch3_adapter(args) -> int:
    from depthcast.experiments import ch3_adapter

    p = load_params(args.params)
    result = ch3_adapter.run(args.step, p)
    if args.step == "evaluate":
        print(f"ch3 adapter: M day mIoU {result['day']['exact']['miou']:.4f}")
        for key, name in (("night", "rendered night"), ("generated_night", "generated night (thesis protocol)")):
            night = result[key]
            print(f"  {name} mIoU (renderer's labels / M on the day frame): "
                  + ", ".join(f"{s} {night[s]['exact']['miou']:.4f} / {night[s]['m_day']['miou']:.4f}"
                              for s in ch3_adapter.SYSTEMS))
        print(f"wrote {ch3_adapter.METRICS}, {ch3_adapter.SAMPLES}, {ch3_adapter.RESULTS / 'per_image'}/night_*.csv")
    else:
        print(f"wrote {ch3_adapter.run_dir(args.step)} (final loss {result['final_loss']:.4g})")
    return 0


# ---- chapter 3: the a contrario cGAN (depthcast.experiments.ch3) ----
def _ch3(args) -> int:
    from depthcast.experiments import ch3

    p = load_params(args.params)
    result = ch3.run(args.step, p)
    if "final_loss" in result:
        print(f"ch3 {args.step}: {result['steps']} steps, final loss {result['final_loss']:.4g}")
    else:
        print(f"ch3 {args.step}: wrote results/ch3 ({', '.join(sorted(result))})")
    return 0


def _deps(args) -> int:
    from depthcast import pipeline_deps

    root = Path.cwd()
    if args.write:
        changed = pipeline_deps.write(root)
        print(f"dvc.yaml: code deps rewritten for {len(changed)} stages" + (f": {', '.join(changed)}" if changed else ""))
        return 0
    tree, bad = pipeline_deps.Tree(root), 0
    for name, (cmd, deps) in pipeline_deps.dvc_stages(root).items():
        missing, unused = pipeline_deps.check(tree, cmd, deps)
        for f in missing:
            print(f"{name}: missing {f}")
        for d in unused:
            print(f"{name}: unused {d}")
        bad += bool(missing or unused)
    print(f"{bad} stages with code deps that differ from their import closure" + (" (fix: --write)" if bad else ""))
    return 1 if bad else 0


def _lidar_points(args) -> int:
    from depthcast.evaluation import lidar_points

    lidar_points.write(load_params(args.params))
    return 0


def _intervals(args) -> int:
    from depthcast.evaluation import intervals

    intervals.write(args.chapter, load_params(args.params), args.results)
    return 0


def _index(args) -> int:
    from depthcast import index_page

    print(f"wrote {index_page.write()}")
    return 0


def _kernel(args) -> int:
    from depthcast.report.notebooks import register_kernel

    print(f"registered kernel in {register_kernel()}")
    return 0


def _stage_server(args) -> int:
    from depthcast.stage_server import serve

    serve(args.socket)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m depthcast", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, fn, help: str, params: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help, description=help)
        if params:
            p.add_argument("--params", type=Path, default=DEFAULT_PARAMS, help="params file (default: params.yaml)")
        p.set_defaults(fn=fn)
        return p

    p = command("params", _params, "write a complete params.yaml from a preset", params=False)
    p.add_argument("--preset", choices=PRESETS, required=True)
    p.add_argument("-o", "--output", default=str(DEFAULT_PARAMS), help="file to write, '-' for stdout")
    command("validate", _validate, "check params.yaml against the schema")
    command("background", _background, "stage: worked examples of the depth metrics (tab:depth_metrics)")
    p = command("prepare", _prepare, "stage: render a synthetic dataset, or check a real one, into data/synth/NAME")
    p.add_argument("dataset", choices=DATASETS)
    p = command("notebook", _notebook, "stage: execute notebooks/NAME.py with papermill into results/NAME/")
    p.add_argument("name")
    p = command("claims", _claims, "stage: evaluate the claims ledger into results/claims.json", params=False)
    p.add_argument("--results", default=str(layout.RESULTS))
    p.add_argument("-o", "--output", default=str(layout.CLAIMS))
    command("lidar-points", _lidar_points, "stage: the valid LiDAR points of the Eigen test split, per frame and "
            "as a depth histogram, into results/data/lidar_points.{csv,json}")
    p = command("intervals", _intervals, "stage: the bootstrap intervals a chapter's notebook shows, into "
                "results/CHAPTER/intervals.csv")
    p.add_argument("chapter", choices=["ch4", "ch5", "ch6"])
    p.add_argument("--results", default=str(layout.RESULTS))
    command("index", _index, "stage: render results/index.html, the page a reader starts from", params=False)
    command("pretrain", _pretrain, "stage: pre-train the encoder on the synthetic object crops (ImageNet stand-in)")
    p = command("train", _train, "stage: train a depth model of a chapter into runs/CHAPTER/MODEL")
    p.add_argument("chapter", choices=["ch4", "ch4_instance", "ch5", "ch6"],
                   help="ch4: the Monodepth2-style baseline; ch4_instance: a key of ch4.variants; "
                        "ch5: a key of ch5.variants; ch6: a key of ch6.variants")
    p.add_argument("model")
    p.add_argument("--seed", type=int, default=None,
                   help="train under this seed instead of params' (a replicate: ch4.replicates); needs --run-dir")
    p.add_argument("--run-dir", type=Path, default=None, help="where to train (default runs/CHAPTER/MODEL)")
    p = command("ch5-pose", _ch5_pose, "stage: train a tab:pose model on odometry 00-08 into runs/ch5/pose_MODEL, "
                "or score one on 09/10 into results/ch5/pose/MODEL.json")
    p.add_argument("step", choices=("train", "evaluate"))
    p.add_argument("models", nargs="+", choices=("ours", "monodepth2", "mean_odometry"), metavar="MODEL",
                   help="ours | monodepth2 (train, evaluate) | mean_odometry (evaluate); several in one process")
    p = command("ch5-diagnose", _ch5_diagnose, "stage: does a chapter-5 forecaster forecast? (still context, "
                "scored at t, forecast pose direction) into results/ch5/diagnosis/MODEL.json")
    p.add_argument("models", nargs="+", metavar="MODEL", help="keys of ch5.variants")
    command("ch5-references", _ch5_references, "stage: score tab:depth-accuracy's reference rows (copy-last scan, "
            "train mean, the baseline's D(t)) at 0.5 s and 1 s into results/ch5/{metrics,per_image,samples}/")
    p = command("ch6-evaluate", _ch6_evaluate, "stage: score each of the scored states of a chapter-6 variant into "
                "results/ch6/{metrics,per_image,samples}/MODEL/tTGT.* (E2 also vae_spread.json)")
    p.add_argument("model", help="a key of ch6.variants")
    command("ch6-generalise", _ch6_generalise, "stage: score the generalisation study's models on the shifted "
            "test sets into results/ch6/{metrics,per_image}/generalisation/")
    command("ch4-segmenter", _ch4_segmenter, "stage: train and score chapter 4's instance segmenter (Mask R-CNN)")
    p = command("ch4-object-poses", _ch4_object_poses, "stage: score a chapter-4 model's object motions against "
                "the renderer's into results/ch4/object_poses/MODEL.*")
    p.add_argument("model")
    p = command("ch4-diagnose", _ch4_diagnose, "stage: the chapter-4 diagnosis probes (per-instance depth scale, "
                "induced-flow error, centroid motion, still-input poses) into results/ch4/diagnosis/MODEL.*")
    p.add_argument("model")
    p = command("bench", _bench, "run benchmarks/NAME.py, write results/bench/NAME.json")
    p.add_argument("name")
    p.add_argument("--dir", default="benchmarks", help="folder holding the benchmark modules")
    p = command("evaluate", _evaluate, "stage: evaluate a depth model on the KITTI test split into "
                "results/CHAPTER/{metrics,per_image,samples}/MODEL.*")
    p.add_argument("--chapter", required=True, choices=("ch3", "ch4", "ch5", "ch6"))
    p.add_argument("--model", required=True, help="result name (e.g. monodepth2, A6, ours_0.5s)")
    p.add_argument("--family", required=True, help="model family (depthcast.models.registry.FAMILIES)")
    p.add_argument("--run-dir", required=True, type=Path, help="what the family's training stage wrote")
    p.add_argument("--results", type=Path, default=layout.RESULTS,
                   help="results root (results/replicates: a run under another seed, ch4.replicates)")
    p.add_argument("--target-offset", type=int, default=None,
                   help="score against the GT of frame t+N: the forecast horizon of a model that predicts the "
                        "present (a reference; today's depth reused as the forecast); a forecaster has its own")
    p = command("reference", _reference, "stage: fit a reference predictor (train_mean) into runs/references/")
    p.add_argument("name")
    p.add_argument("--run-dir", type=Path, default=layout.REFERENCE_RUNS)
    p = command("ch3-adapter", _ch3_adapter, "stage: chapter 3 day→night adapter (M, CycleGAN, two-phase and "
                "end-to-end adapters, evaluation)")
    p.add_argument("step", choices=("segmenter", "cyclegan", "two_phase", "end_to_end", "test_generator", "evaluate"))
    p = command("ch3", _ch3, "stage: chapter 3 a contrario cGAN (depth, segmenter, label2image, high_resolution, "
                "image2label, classifier, single_label)")
    p.add_argument("step", choices=("depth", "segmenter", "label2image", "high_resolution", "image2label",
                                    "classifier", "single_label"))
    p = command("deps", _deps, "check dvc.yaml's code deps against each stage's import closure", params=False)
    p.add_argument("--write", action="store_true", help="rewrite the code deps of dvc.yaml to the closures")
    command("kernel", _kernel, "register this interpreter as the 'depthcast' Jupyter kernel", params=False)
    p = command("stage-server", _stage_server, "serve stage commands from one process that imported torch once "
                "(set DEPTHCAST_STAGE_SERVER=SOCKET for the commands; stage_server.py)")
    p.add_argument("socket", type=Path)
    return parser


def check_writable(*folders: Path) -> None:
    """Fail before any long work when an output folder cannot be written (a read-only ``results/``,
    a file where a folder belongs), rather than after it, with nothing saved. Creates nothing: the
    probe is a temporary file in the folder, or in its nearest existing parent."""
    for folder in folders:
        existing = Path(folder)
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            raise UserError(f"{folder}: cannot write there ({existing} is a file, not a folder); nothing was computed")
        try:
            with tempfile.TemporaryFile(dir=existing):
                pass
        except OSError as err:
            raise UserError(f"{folder}: cannot write there ({err.strerror or err}); nothing was computed") from None


# The disk, not the code: these end in one line naming the file, not a traceback.
_DISK_ERRORS = {errno.ENOSPC: "free space on that disk, then rerun", errno.EDQUOT: "free space (disk quota), then rerun",
                errno.EROFS: "the file system is read-only", errno.EACCES: "no permission there",
                errno.EPERM: "no permission there"}


def _innermost_argument(tb, function, name: str) -> str | None:
    """Argument ``name`` of the innermost call of ``function`` on the traceback ``tb``.

    Writes through a file object raise ``OSError`` without a file name, and safetensors' errors
    name no file; every output of a stage goes through :func:`depthcast.io.atomic_write` and every
    weights file through :func:`safetensors.torch.load_file`, so their frames know the path."""
    path = None
    while tb is not None:
        if tb.tb_frame.f_code is function.__code__:
            path = tb.tb_frame.f_locals.get(name)
        tb = tb.tb_next
    if path is None:
        return None
    return os.fspath(path) if isinstance(path, (str, os.PathLike)) else getattr(path, "name", None)


def _bad_weights_file(err: BaseException) -> str | None:
    """The weights or checkpoint file that ``err`` (truncated, not that format at all) came from, else None."""
    if type(err).__name__ == "SafetensorError":
        from safetensors.torch import load_file

        return _innermost_argument(err.__traceback__, load_file, "filename") or "(the error names no file)"
    if isinstance(err, (RuntimeError, EOFError, pickle.UnpicklingError)) and "torch" in sys.modules:
        import torch

        return _innermost_argument(err.__traceback__, torch.load, "f")   # a torch.save file, e.g. checkpoint.pt
    return None


RESUMABLE = {"train"}  # commands whose run folders persist in dvc.yaml

# The commands that compute: params.yaml's ``runtime`` section is applied to their process before
# anything else (runtime.py; it must precede torch's import), and each of their stages declares
# ``runtime`` in dvc.yaml (tests/test_runtime.py). The others compute nothing that it changes:
# ``validate`` only reads, and a notebook renders what the stages wrote.
RUNTIME_COMMANDS = frozenset({
    "background", "prepare", "lidar-points", "intervals", "pretrain", "train", "ch5-pose", "ch5-diagnose",
    "ch5-references", "ch6-evaluate", "ch6-generalise", "ch4-segmenter", "ch4-object-poses", "ch4-diagnose",
    "bench", "evaluate", "reference", "ch3-adapter", "ch3", "stage-server",
})


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        start = time.perf_counter()
        if args.command in RUNTIME_COMMANDS:
            apply_runtime(load_params(args.params).runtime)
        if args.command in RESUMABLE:  # under dvc repro: resume a killed run, or start afresh (stage_resume.py)
            prepare_from_dvc()
        code = args.fn(args)
        if not code:  # a stage that succeeded records its own wall time (stage_times.py)
            record_from_dvc(time.perf_counter() - start)
        return code
    except ConfigError as err:
        print(f"depthcast: bad parameters: {err}", file=sys.stderr)
        return 2
    except (UserError, FileNotFoundError) as err:  # bad input: one line; anything else is a bug
        print(f"depthcast: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        if err.errno not in _DISK_ERRORS:
            raise
        where = err.filename or _innermost_argument(err.__traceback__, atomic_write, "path") or "(the error names no file)"
        print(f"depthcast: {err.strerror}: {where} ({_DISK_ERRORS[err.errno]})", file=sys.stderr)
        return 1
    except Exception as err:
        weights = _bad_weights_file(err)
        if weights is None:
            raise
        print(f"depthcast: {weights}: not a readable weights file ({err}); retrain it or restore it", file=sys.stderr)
        return 1
