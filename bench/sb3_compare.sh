#!/usr/bin/env bash
# Learner throughput vs Stable-Baselines3 DDPG, same network sizes (40/60),
# same batch, one thread each, measured back to back (issue 3 §6).
#
#   bench/sb3_compare.sh [batch]        (default 256)
#
# Installs torch (CPU use; the PyPI wheel without its CUDA side packages),
# stable-baselines3 and gymnasium into a venv (default target/sb3-venv, or
# $SB3_VENV) on first use; builds the ward-rl bench in release.
set -euo pipefail
cd "$(dirname "$0")/.."
batch="${1:-256}"
venv="${SB3_VENV:-target/sb3-venv}"
if ! "$venv/bin/python" -c "import stable_baselines3, torch" 2>/dev/null; then
    python3 -m venv "$venv"
    # torch's PyPI wheel depends on ~3 GB of CUDA packages this CPU benchmark never loads.
    "$venv/bin/pip" install -q --no-deps torch
    "$venv/bin/pip" install -q stable-baselines3 gymnasium numpy filelock sympy networkx jinja2 fsspec typing-extensions
fi
cargo build -q --release -p ward-rl --example bench_learner
echo "== ward-rl (Rust, nalgebra, 1 thread)"
ours=$(taskset -c 0 ./target/release/examples/bench_learner "$batch" 13)
echo "$ours"
echo "== Stable-Baselines3 DDPG (PyTorch, 1 thread)"
theirs=$(OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 taskset -c 0 "$venv/bin/python" bench/sb3_ddpg.py "$batch" 13)
echo "$theirs"
u_ours=$(echo "$ours" | awk '/^ddpg_updates_per_s/ {print $2}')
u_sb3=$(echo "$theirs" | awk '/^sb3_updates_per_s/ {print $2}')
s_sb3=$(echo "$theirs" | awk '/^sb3_learn_steps_per_s/ {print $2}')
python3 -c "print(f'ratio updates/s ward-rl / sb3 = {$u_ours/$u_sb3:.2f}  (vs sb3 learn() steps/s: {$u_ours/$s_sb3:.2f})')"
