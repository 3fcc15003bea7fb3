#!/usr/bin/env bash
# One-shot environment setup for a fresh machine (no robot, no GPU needed).
# - system library libusb-1.0 (open3d fails to import without it)
# - a virtual environment with torch installed first (CPU build where no GPU)
# - the project with its dev extras
# - opencv-python (pulled in by sapien) replaced by opencv-python-headless
set -euo pipefail
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
TORCH_VERSION="${TORCH_VERSION:-2.13.0}"

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "[setup] installing system library libusb-1.0 (needed by open3d)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || {
    $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q libusb-1.0-0 >/dev/null; }
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
$PIP install -q --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  echo "[setup] installing torch==$TORCH_VERSION first (keeps pip off the multi-GB CUDA build on CPU machines)"
  $PIP install -q "torch==$TORCH_VERSION"
fi
echo "[setup] installing tro-deploy and its dependencies"
$PIP install -q -e ".[dev]"

# sapien depends on opencv-python, which shares the cv2 package directory with
# opencv-python-headless; removing one breaks the other, so reinstall headless.
if $PIP show -q opencv-python >/dev/null 2>&1; then
  HEADLESS=$($PIP show opencv-python-headless | awk '/^Version:/{print $2}')
  $PIP uninstall -q -y opencv-python
  $PIP install -q --force-reinstall --no-deps "opencv-python-headless==$HEADLESS"
fi
"$VENV/bin/python" -c "import open3d, cv2, sapien, placo, pytorch_kinematics, torch" \
  && echo "[setup] environment ready in $VENV"
