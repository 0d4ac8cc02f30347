#!/usr/bin/env bash
# mi_splat: one entry point that sets itself up on a fresh Debian/Ubuntu machine.
#
#   ./run.sh demo [ARGS]    render scenes/cornell_box.xml to out/cornell_box.{exr,png} and
#                           out/cornell_box_vs_path.png (path at equal time)
#                           (ARGS go to `python -m mi_splat render`, e.g. --res 1000)
#   ./run.sh test [ARGS]    run the test suite in 2 processes (ARGS go to pytest)
#   ./run.sh bench [ARGS]   run benchmarks/cornell_box.py
#   ./run.sh notebooks      run the notebooks and save them with their outputs
#   ./run.sh bench-table1   the paper's Table 1 (Sibenik, Sponza) re-measured
#   ./run.sh bench-glossy   the glossy Cornell box with the paper's radiance-caching settings
#   ./run.sh bench-walkthrough  a progressive Sponza walkthrough (frames per second)
#   ./run.sh bench-sun-sky  Sponza under a sun and a sky at 512^2, against path
#   ./run.sh setup          only install: libLLVM >= 16, .venv, the package
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
apt_updated=""
apt_install() {
    [ -n "$apt_updated" ] || { as_root apt-get update -qq; apt_updated=1; }
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "$@" >/dev/null
}

setup() {
    # Dr.Jit's LLVM backend needs a shared libLLVM >= 16 (LLVM 14/15 crash on
    # the first kernel with "Cannot select ... fminimum").
    if ! ldconfig -p | grep -qE 'libLLVM(-|\.so\.)(1[6-9]|[2-9][0-9])'; then
        echo "[setup] installing a shared libLLVM >= 16" >&2
        [ -n "$apt_updated" ] || { as_root apt-get update -qq; apt_updated=1; }
        for v in 19 18 17 16; do
            if apt-cache show "libllvm$v" >/dev/null 2>&1; then apt_install "libllvm$v"; break; fi
        done
    fi
    if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
        echo "[setup] installing python3-venv" >&2
        apt_install python3-venv
    fi
    [ -x .venv/bin/python ] || python3 -m venv .venv
    # (Re)install when pyproject.toml changes
    stamp=.venv/.mi_splat-installed
    want=$(sha1sum pyproject.toml | cut -d' ' -f1)
    if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
        echo "[setup] installing mi_splat and its dependencies into .venv" >&2
        .venv/bin/python -m pip install -q --upgrade pip >/dev/null
        .venv/bin/python -m pip install -q -e ".[eval,test,denoise,cluster]"
        echo "$want" > "$stamp"
    fi
}

cmd=${1:-help}; shift || true
case "$cmd" in
    setup) setup ;;
    demo)  setup; exec .venv/bin/python -m mi_splat render scenes/cornell_box.xml --spp 16 \
                       --experimental weighting=smooth --compare -o out/cornell_box.exr "$@" ;;
    # (two test processes: a cold run is mostly LLVM compiling one kernel at a
    # time, and two overlap on two cores: 548 s against 771 s from an empty
    # kernel cache; MI_SPLAT_TEST_WORKERS=0 runs them in this process)
    test)  setup; exec .venv/bin/python -m pytest -q -n "${MI_SPLAT_TEST_WORKERS:-2}" "$@" ;;
    bench) setup; exec .venv/bin/python benchmarks/cornell_box.py "$@" ;;
    notebooks) setup; exec .venv/bin/python notebooks/regenerate.py "$@" ;;
    bench-table1) setup; exec .venv/bin/python benchmarks/table1.py "$@" ;;
    bench-glossy) setup; exec .venv/bin/python benchmarks/cornell_glossy.py "$@" ;;
    bench-walkthrough) setup; exec .venv/bin/python benchmarks/walkthrough.py "$@" ;;
    bench-sun-sky) setup; exec .venv/bin/python benchmarks/equal_error.py --scene sponza_sun_sky \
                       --res 512 --accuracy 0.1 --ref-spp 4096 \
                       --path-spp 16,32,64,128,256,512,1024 "$@" ;;
    *)     sed -n '2,13p' "$0"; exit 2 ;;
esac
