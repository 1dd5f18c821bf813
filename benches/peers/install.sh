#!/usr/bin/env bash
# Installs the peers for the side-by-side runs (not needed for the tests): Open3D from PyPI,
# PCL 1.13 from Debian, OpenCV (for the NLM comparison) from PyPI, and builds pcl_bench. Idempotent.
set -euo pipefail
cd "$(dirname "$0")"
python3 -c "import open3d" 2>/dev/null || python3 -m pip install -q open3d
python3 -c "import cv2" 2>/dev/null || python3 -m pip install -q opencv-python-headless  # compare_nlm.sh
if ! pkg-config --exists pcl_filters-1.13 2>/dev/null && ! pkg-config --exists pcl_filters 2>/dev/null; then
  apt-get update -qq && apt-get install -y -qq libpcl-dev pcl-tools libusb-1.0-0 >/dev/null
fi
[ -x pcl_bench ] && [ pcl_bench -nt pcl_bench.cpp ] || bash build_pcl_bench.sh
