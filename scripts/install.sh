#!/usr/bin/env bash
# Create .venv (if needed) and install torch-effort with every extra its tests use: dev, the baselines
# (CasADi/IPOPT and SciPy, which the benchmark tests compare against), surrogate (+ tract, an
# independent ONNX engine), plot, motion, cluster (Ray and the Hydra launchers) and web (playwright,
# which drives the system's Chromium in tests/test_web.py; it downloads no browser, and none is
# installed here: that needs root, `apt-get install chromium`, which .ci/run does).
# torch: the CPU build torch==2.13.0 goes in first when no torch is installed (a plain `pip install
# torch` would pull a multi-GB CUDA build); an existing torch in the venv is kept.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
python -c "import torch" 2>/dev/null || python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[dev,baselines,surrogate,surrogate-check,plot,motion,cluster,web]"
# the Node.js consumer of exported surrogates (surrogate/node, run by tests/test_surrogate_export.py):
# onnxruntime-node ships its CPU binding; ONNXRUNTIME_NODE_INSTALL=skip stops its postinstall from
# downloading GPU binaries from outside. Without npm the Node.js test skips.
if command -v npm >/dev/null 2>&1; then
    ONNXRUNTIME_NODE_INSTALL=skip npm install --prefix surrogate/node --no-audit --no-fund --loglevel=error >/dev/null
else
    echo "npm not found: surrogate/node not installed (tests/test_surrogate_export.py needs it where node is installed)"
fi
python -c "import torch, torch_effort; print('torch', torch.__version__, '| torch_effort', torch_effort.__version__)"
# the Khronos glTF validator (npm gltf-validator, pinned in tools/gltf/package-lock.json) that tests/test_motion.py
# runs on the .glb it writes; quiet, and a second run changes nothing; without npm that test is skipped
if command -v npm >/dev/null; then npm install --prefix tools/gltf --no-audit --no-fund --loglevel=error >/dev/null || echo "install.sh: npm install in tools/gltf failed: the glTF validator test will be skipped" >&2; fi
# the web page's npm packages (three, onnxruntime-web; web/package-lock.json): the page loads them from
# web/node_modules, nothing from outside; without npm tests/test_web.py skips (CI refuses to run)
if command -v npm >/dev/null; then npm install --prefix web --no-audit --no-fund --loglevel=error >/dev/null || echo "install.sh: npm install in web failed: the web page and its tests need it" >&2; fi
