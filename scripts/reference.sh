#!/usr/bin/env bash
# The reference reproduction (REPRODUCTION.md): the toy experiments, fig2,
# fig5, fig4 and fig6 at SCALE (default quick; SPECS=... to choose, e.g. add
# fig1, whose claims fig2's DDPG rows test on the same batches, or
# `SPECS=fig1 SCALE=medium` for claim 2b at five times quick's iterations;
# BATCHRL=... runs another copy of the binary), one after another, each
# resumable (run it again after an interruption), then their summaries and
# figures copied to results/reference/<spec>/. Wall times are appended to
# results/reference/timings.tsv and the sweeps' progress lines (per-cell wall
# times, behavioural returns) to results/reference/sweep-SCALE.log.
set -euo pipefail
cd "$(dirname "$0")/.."
scale="${SCALE:-quick}"
bin=${BATCHRL:-target/release/batchrl}
ref=results/reference
mkdir -p "$ref"
[ -f "$ref/timings.tsv" ] || printf 'spec\tscale\tstarted (UTC)\tseconds\n' >"$ref/timings.tsv"

timed() {
    local spec=$1
    shift
    local start
    start=$(date +%s)
    "$@" 2> >(tee -a "$ref/sweep-$scale.log" >&2)
    printf '%s\t%s\t%s\t%s\n' "$spec" "$scale" "$(date -u -d "@$start" +%FT%TZ)" \
        "$(($(date +%s) - start))" >>"$ref/timings.tsv"
}

for spec in ${SPECS:-toy fig2 fig5 fig4 fig6}; do
    if [ "$spec" = toy ]; then
        mkdir -p "$ref/toy"
        timed toy "$bin" toy --spec experiments/toy.toml --scale "$scale" --out "$ref/toy/report-$scale.txt"
        continue
    fi
    timed "$spec" "$bin" run "experiments/$spec.toml" --scale "$scale" ${JOBS:+--jobs "$JOBS"}
    out="results/$spec/$scale"
    mkdir -p "$ref/$spec/$scale"
    cp "$out/summary.md" "$ref/$spec/$scale/summary.md"
    cp "$out"/figures/*.png "$ref/$spec/$scale/"
done
