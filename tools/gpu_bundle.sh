#!/usr/bin/env bash
# Site bundles for a GPU machine that reaches no package registry (see ../shared/device/README.md):
# the Python wheels are unpacked here into a site folder, trimmed (tests, examples, Ray's Java jars,
# pyarrow's Flight/S3 libraries), compressed with xz and split into parts that fit one transfer
# beside the repository. Unpacking there needs only tar and xz, no pip.
#
#   bash tools/gpu_bundle.sh bench   # .device/b1..bN: warp, tyro, tqdm, pyyaml, gymnasium, pytest (the
#                                    # tabular jobs and tools/bench*.py; ~100 MB, 2 parts)
#   bash tools/gpu_bundle.sh full    # .device/s1..sN: + Ray Tune, mujoco, mujoco-warp and
#                                    # gymnasium-robotics' Fetch assets (sweeps, fetch; ~180 MB, 4 parts)
#
# On the machine, call by call: carry .device/X1 and run `mkdir -p /tmp/Xwhl && cp .device/X1/* /tmp/Xwhl/`,
# the same for every part, then carry the last part with tools/gpu_run.sh's variables set (see there).
# PART_MB (default 48) keeps a part plus the tracked tree under a 64 MiB transfer.
set -euo pipefail
what=${1:?"bench or full"}
root=$(git rev-parse --show-toplevel)
cd "$root"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
pkgs=("warp-lang==${WARP_VERSION:-1.19.0}" tyro tqdm pyyaml gymnasium pytest)
if [ "$what" = full ]; then
  pkgs+=("ray[tune]==${RAY_VERSION:-2.61.0}" "mujoco==${MUJOCO_VERSION:-4.0.1}" "mujoco-warp==${MJW_VERSION:-4.0.0}"
         etils glfw pyopengl absl-py)
fi
python3 -m pip download -q --only-binary=:all: --python-version "${PY_VERSION:-3.12}" --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  --platform any -d "$tmp/wheels" "${pkgs[@]}" 2>&1 | grep -v "^WARNING: Location" || true
site="$tmp/site"
mkdir -p "$site"
for w in "$tmp"/wheels/*.whl; do
  case $(basename "$w") in
    numpy-*|mujoco_studio*) continue ;;  # the machine has NumPy; `import mujoco` needs no studio
  esac
  python3 - "$w" "$site" <<'PY'  # unzip, keeping the file modes (Ray's gcs_server and raylet are executables)
import os, sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    for info in z.infolist():
        path = z.extract(info, sys.argv[2])
        if info.external_attr >> 16 & 0o777:
            os.chmod(path, info.external_attr >> 16 & 0o777)
PY
done
rm -rf "$site"/warp/tests "$site"/warp/examples "$site"/ray/jars "$site"/pyarrow/tests "$site"/pyarrow/include \
  "$site"/pyarrow/*flight* "$site"/pyarrow/_s3fs* "$site"/pyarrow/libarrow_s3* "$site"/pyarrow/_pyarrow_cpp_tests* \
  "$site"/pyarrow/libarrow_python.so "$site"/pyarrow/libarrow_python.so.*.*.* "$site"/pandas/tests "$site"/bin
find "$site" -name __pycache__ -prune -exec rm -rf {} +
if [ "$what" = full ]; then  # the Fetch model files only (warp_sro.fetch.env.model_path finds them)
  assets=$("${PYTHON:-.venv/bin/python}" -c "import gymnasium_robotics, os; print(os.path.dirname(gymnasium_robotics.__file__))")/envs/assets
  mkdir -p "$site"/gymnasium_robotics/envs/assets/stls
  : > "$site"/gymnasium_robotics/__init__.py
  cp -r "$assets"/fetch "$assets"/textures "$site"/gymnasium_robotics/envs/assets/
  cp -r "$assets"/stls/fetch "$site"/gymnasium_robotics/envs/assets/stls/
fi
prefix=$([ "$what" = full ] && echo s || echo b)
tar -cf - -C "$site" . | xz -T0 -9 > "$tmp/site.tar.xz"
rm -rf .device/"$prefix"[0-9]*
split -b "${PART_MB:-48}M" -d "$tmp/site.tar.xz" "$tmp/part."
n=0
for f in "$tmp"/part.*; do n=$((n + 1)); mkdir -p ".device/$prefix$n"; mv "$f" ".device/$prefix$n/${prefix}part.${f##*.}"; done
grep -qxF '/.device/' .git/info/exclude 2>/dev/null || echo '/.device/' >> .git/info/exclude
du -sh .device/"$prefix"[0-9]*
echo "ready: $n parts .device/${prefix}1 ... .device/$prefix$n (copy each to /tmp/${prefix}whl on the machine)"
