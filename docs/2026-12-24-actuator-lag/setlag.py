"""A copy of a trained model folder with model.input_lag_s set in its config (resealed): setlag.py SRC DST TAU,TAU."""

import json
import shutil
import sys
from pathlib import Path

from ddk import modelfile
from pipeline.artifacts.folder import build_manifest

src, dst, taus = Path(sys.argv[1]), Path(sys.argv[2]), [float(t) for t in sys.argv[3].split(",")]
shutil.rmtree(dst, ignore_errors=True)
shutil.copytree(src, dst)
stage = json.loads((dst / "manifest.json").read_text())["stage"]
(dst / "manifest.json").unlink()
desc = json.loads((dst / "config.json").read_text())
desc["model"]["input_lag_s"] = taus
desc.get("files", {}).pop("manifest.json", None)
modelfile.write_config(dst, desc)
(dst / "manifest.json").write_text(build_manifest(dst, stage).to_json())
print("ok", dst)
