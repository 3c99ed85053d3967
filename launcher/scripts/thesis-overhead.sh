#!/usr/bin/env bash
# Issue 13's measures on configs/thesis-ablator, taken one after the other so that the
# machine's drift falls on the coupled run and its parts alike:
#
#   launcher/scripts/thesis-overhead.sh [ROUNDS] [PHASE_STEPS]
#
# Each round (default 3) runs a copy of the thesis case whose phases start at steps 0,
# PHASE_STEPS and 2 PHASE_STEPS (default 10: fixed, free, fracture), outputs and checkpoints
# off, for 3 PHASE_STEPS steps (`launcher start --steps`), with the two parts alone on the
# same machine right before it and right after it:
#
#   fluid-solver bench --grid 256x128x256 --threads T --steps 10          (no bodies)
#   solid-solver bench --geometry fibres --threads T --steps 10 --substeps R
#
# (T = $THREADS, default 2, the case's threads on a 2-core machine; R = the free phase's
# sub-steps a fluid step, before the first run the bench's default, the case's R). Per phase
# it prints the median coupled step (`wall_s` of the run's coupling-steps.csv, the first step,
# the set-up, left out) with the medians of its split there (fluid_s, solid_s, exchange_s) and
# the ratio
#
#   coupled step / (fluid bench step + R x solid bench ns per bond x the case's bonds)
#
# with each bench the mean of its runs before and after the coupled run: the machine's pace
# drifts over the minute a round takes, and the mean brackets the run.
#
# and, at the end, the medians of the rounds. The immersed boundary's and the solid's split
# per step are the programs' own log lines (shown per round).
set -euo pipefail
rounds=${1:-3}
k=${2:-10}
threads=${THREADS:-2}
root=$(cd "$(dirname "$0")/../.." && pwd)
bin="$root/target/release"
for p in launcher fluid-solver solid-solver; do
  [ -x "$bin/$p" ] || (cd "$root" && cargo build --release -p "$p")
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
case_dir="$work/thesis"
mkdir -p "$case_dir"
# The phases moved, outputs and checkpoints off (the keys as configs/thesis-ablator has them).
sed -e "s/^fixed_steps = .*/fixed_steps = $k/" \
    -e "s/^fracture_from = .*/fracture_from = $((2 * k))/" \
    -e "s/^output_every = .*/output_every = 0/" \
    -e "s/^checkpoint_every = .*/checkpoint_every = 0/" \
    -e "s/^vtk = true/vtk = false/" \
    -e "/^\[solid.output.histograms\]/,/^\[/ s/^enabled = true/enabled = false/" \
    "$root/configs/thesis-ablator/case.toml" >"$case_dir/case.toml"
for key in "fixed_steps = $k" "fracture_from = $((2 * k))" "output_every = 0" "checkpoint_every = 0"; do
  grep -q "^$key\$" "$case_dir/case.toml" || { echo "thesis-overhead.sh: could not set $key" >&2; exit 2; }
done

median() { sort -g | awk '{v[NR] = $1} END {if (NR == 0) print "nan"; else if (NR % 2) print v[(NR + 1) / 2]; else print (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
# phase rows of coupling-steps.csv: column NAME of steps [a, b) (1-based step numbers)
column() { awk -F, -v name="$2" -v a="$3" -v b="$4" 'NR == 1 {for (i = 1; i <= NF; i++) c[$i] = i; next} $1 >= a && $1 < b {print $c[name]}' "$1"; }

summary="$work/summary"
: >"$summary"
# The two benches (fluid s a step, solid ns a bond), R sub-steps an advance (empty: the
# bench's default).
benches() {
  local f s
  f=$("$bin/fluid-solver" bench --grid 256x128x256 --threads "$threads" --steps 10 | grep -o "median_step_s=[0-9.e+-]*" | cut -d= -f2)
  s=$("$bin/solid-solver" bench --geometry fibres --threads "$threads" --steps 10 ${1:+--substeps "$1"} | tail -1 | grep -o "ns_per_bond_step=[0-9.]*" | cut -d= -f2)
  echo "$f $s"
}
sub=""
for r in $(seq "$rounds"); do
  read -r fl0 sl0 < <(benches "${sub%.*}")
  "$bin/launcher" start --replace --no-progress --steps $((3 * k)) "$case_dir" >"$work/run.log" 2>&1 \
    || { tail -20 "$work/run.log" >&2; exit 1; }
  out="$case_dir/output"
  csv="$out/coupling-steps.csv"
  bonds=$(grep -ho "bonds=[0-9]*" "$out/solid.log" | head -1 | cut -d= -f2)
  sub=$(column "$csv" substeps $((k + 1)) $((2 * k + 1)) | median)
  read -r fl1 sl1 < <(benches "${sub%.*}")
  fl=$(awk -v a="$fl0" -v b="$fl1" 'BEGIN {print (a + b) / 2}')
  sl=$(awk -v a="$sl0" -v b="$sl1" 'BEGIN {print (a + b) / 2}')
  line="round $r: fluid bench $fl0 / $fl1 s, solid bench $sl0 / $sl1 ns (before / after; R = ${sub%.*}, $bonds bonds)"
  for phase in fixed:2:$((k + 1)) free:$((k + 1)):$((2 * k + 1)) fracture:$((2 * k + 1)):$((3 * k + 1)); do
    IFS=: read -r name a b <<<"$phase"
    wall=$(column "$csv" wall_s "$a" "$b" | median)
    rr=$(column "$csv" substeps "$a" "$b" | median)
    ratio=$(awk -v w="$wall" -v f="$fl" -v R="$rr" -v s="$sl" -v n="$bonds" 'BEGIN {printf "%.3f", w / (f + R * s * 1e-9 * n)}')
    # The step's split as coupling-steps.csv has it (medians of the phase's steps).
    pf=$(column "$csv" fluid_s "$a" "$b" | median)
    ps=$(column "$csv" solid_s "$a" "$b" | median)
    px=$(column "$csv" exchange_s "$a" "$b" | median)
    line+=" | $name $(printf %.3f "$wall") s ($(printf 'fluid %.3f + solid %.3f + exchange %.4f' "$pf" "$ps" "$px")), ratio $ratio"
    echo "$name $wall $ratio $pf $ps $px" >>"$summary"
  done
  echo "$line"
  grep -h "immersed boundary per step" "$out/fluid.log" | sed 's/.*INFO /   fluid: /'
  grep -h "solid per step" "$out/solid.log" | sed 's/.*INFO /   solid: /'
done
echo "medians of $rounds rounds:"
# the median over the rounds of field $2 of phase $1's summary lines
rounds_median() { awk -v n="$1" -v f="$2" '$1 == n {print $f}' "$summary" | median; }
for name in fixed free fracture; do
  w=$(rounds_median "$name" 2)
  q=$(rounds_median "$name" 3)
  pf=$(rounds_median "$name" 4)
  ps=$(rounds_median "$name" 5)
  px=$(rounds_median "$name" 6)
  printf '  %-8s coupled step %.3f s (fluid %.3f + solid %.3f + exchange %.4f), ratio %.3f\n' "$name" "$w" "$pf" "$ps" "$px" "$q"
done
