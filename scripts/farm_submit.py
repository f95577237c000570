"""Put a batch manifest on a farm: check the manifest and the job template, and print how to
run it, with openjd-cli on this machine (as a Deadline Cloud worker would) or, with --bundle,
as an AWS Deadline Cloud job bundle.

    .venv/bin/python scripts/farm_submit.py shots.json --reports out/reports [--python PY | --blender BIN]
        [--bundle DIR]

The manifest is the one bake.py --batch reads. Every shot is checked as the batch checks it (its
input, armature and output given; no output over an input or another shot's files) and the job
template is validated with openjd-model against the job's parameters: farm/ridealong-bake.yaml,
whose workers run scripts/bake.py with a Python that has bpy, or with --blender
farm/ridealong-bake-extension.yaml, whose workers run `BIN -b --command ridealong` with the
extension installed.
Prints the `openjd run` line; with --bundle DIR writes DIR/template.yaml and
DIR/parameter_values.yaml and prints the `deadline bundle submit` line (the Deadline Cloud CLI
must be configured where it runs). Exit 2 with one line on bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys

import bake as bake_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEMPLATE = os.path.join(ROOT, "farm", "ridealong-bake.yaml")
EXTENSION_TEMPLATE = os.path.join(ROOT, "farm", "ridealong-bake-extension.yaml")


def job_parameters(manifest, reports, python=None, blender=None) -> dict:
    """The template's parameters for the manifest (checked as --batch checks it)."""
    shots = bake_cli.Manifest.load(manifest)
    shots.check_outputs()
    for i in range(len(shots)):
        try:
            shots.shot(i)
        except bake_cli.CliError as e:
            raise bake_cli.CliError(f"shot {i + 1}: {e}") from None
    params = {
        "Manifest": os.path.abspath(manifest),
        "ShotCount": str(len(shots)),
        "ReportDir": os.path.abspath(reports),
    }
    if blender is not None:
        return dict(params, Blender=blender)
    return dict(params, Python=python or sys.executable, BakeScript=os.path.join(ROOT, "scripts", "bake.py"))


def template_for(params) -> str:
    return EXTENSION_TEMPLATE if "Blender" in params else TEMPLATE


def validate(params) -> None:
    """The template decoded and the job made from it with these parameters, by openjd-model."""
    import pathlib

    import yaml
    from openjd.model import create_job, decode_job_template, preprocess_job_parameters

    path = template_for(params)
    with open(path) as fh:
        template = decode_job_template(template=yaml.safe_load(fh))
    values = preprocess_job_parameters(
        job_template=template,
        job_parameter_values=params,
        job_template_dir=pathlib.Path(path).parent,
        current_working_dir=pathlib.Path.cwd(),
    )
    job = create_job(job_template=template, job_parameter_values=values)
    if [s.name for s in job.steps] != ["Bake", "Gather"]:
        raise bake_cli.CliError("the job template must have the steps Bake and Gather")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("manifest")
    ap.add_argument("--reports", required=True, help="the folder for the shots' reports and the summary")
    runner = ap.add_mutually_exclusive_group()
    runner.add_argument("--python", help="the Python with bpy on the workers (default: this one)")
    runner.add_argument(
        "--blender",
        metavar="BIN",
        help="the Blender binary on the workers, with the extension enabled: bake with its --command",
    )
    ap.add_argument("--bundle", help="write a Deadline Cloud job bundle into this folder")
    args = ap.parse_args(argv)
    try:
        params = job_parameters(args.manifest, args.reports, args.python, args.blender)
        validate(params)
    except bake_cli.CliError as e:
        print(f"farm_submit.py: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - openjd-model's validation errors, as one line
        print(f"farm_submit.py: error: the job does not validate: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    template = template_for(params)
    line = ["openjd", "run", template] + [a for k, v in params.items() for a in ("-p", f"{k}={v}")]
    print("checked: " + json.dumps({"shots": int(params["ShotCount"]), "template": template}))
    print(" ".join(shlex.quote(a) for a in line + ["--step", "Gather", "--run-dependencies"]))
    if args.bundle:
        import yaml

        os.makedirs(args.bundle, exist_ok=True)
        shutil.copyfile(template, os.path.join(args.bundle, "template.yaml"))
        values = {"parameterValues": [{"name": k, "value": v} for k, v in params.items()]}
        with open(os.path.join(args.bundle, "parameter_values.yaml"), "w") as fh:
            yaml.safe_dump(values, fh, sort_keys=False)
        print(" ".join(shlex.quote(a) for a in ["deadline", "bundle", "submit", args.bundle]))
        if shutil.which("deadline") is None:
            print("(the Deadline Cloud CLI is not installed here: run that line where it is configured)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
