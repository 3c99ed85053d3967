#!/usr/bin/env bash
# Times CaNS (https://github.com/CaNS-World/CaNS) beside `fluid-solver bench` on the same case,
# one after the other, so that the ratio is taken on one machine at one time.
#
#   fluid-solver/scripts/beside-cans.sh CANS_BINARY [ROUNDS] [GRID ...]
#
# CANS_BINARY: CaNS's default build (`make libs && make` in its checkout, one job: its Fortran
# modules do not build in parallel; gfortran, Open MPI and FFTW3 from the distribution). ROUNDS
# (default 3) alternations of CaNS on 1 rank, ours on 1 thread, CaNS on 2 ranks, ours on 2
# threads, for each GRID (default 128x128x128). Prints one line per run and, per grid and
# width, the medians of the rounds and their ratio CaNS / ours.
#
# The case is the bench's (fluid-solver/src/bench.rs, `channel_section`): 1 x 0.5 x 1, Re 500,
# periodic in x and y, a wall at z = 0 and free slip at z = 1, the bulk velocity held at 1,
# dt from the CFL (0.9 ours, CaNS's default 0.95; both at the viscous limit here) evaluated
# every 10 steps (CaNS's icheck = 10), no output. CaNS's time is the median of its per-step
# wall times (is_timing), the first three steps left out; ours is the bench's median.
set -euo pipefail
cans=${1:?usage: beside-cans.sh CANS_BINARY [ROUNDS] [GRID ...]}
rounds=${2:-3}
shift $(($# >= 2 ? 2 : 1))
grids=("$@")
[ ${#grids[@]} -gt 0 ] || grids=(128x128x128)
root=$(cd "$(dirname "$0")/../.." && pwd)
ours="$root/target/release/fluid-solver"
[ -x "$ours" ] || (cd "$root" && cargo build --release -p fluid-solver)
[ -x "$cans" ] || { echo "beside-cans.sh: $cans is not an executable" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

cans_run() { # nx ny nz ranks -> ns per cell and step
  local nx=$1 ny=$2 nz=$3 np=$4 d="$work/cans-$1-$2-$3-$4"
  rm -rf "$d" && mkdir -p "$d/data"
  cat >"$d/input.nml" <<NML
&dns
ng(1:3) = $nx, $ny, $nz
l(1:3) = 1., 0.5, 1.
gtype = 1, gr = 0.
cfl = 0.95, dtmax = 1.e9, dt_f = -1.
visci = 500.
inivel = 'poi'
is_wallturb = F
nstep = 20, time_max = 100., tw_max = 100.
stop_type(1:3) = T, F, F
restart = F, is_overwrite_save = T, nsaves_max = 0
icheck = 10, iout0d = 10, iout1d = 1000000, iout2d = 1000000, iout3d = 1000000, isave = 1000000
cbcvel(0:1,1:3,1) = 'P','P',  'P','P',  'D','N'
cbcvel(0:1,1:3,2) = 'P','P',  'P','P',  'D','N'
cbcvel(0:1,1:3,3) = 'P','P',  'P','P',  'D','D'
cbcpre(0:1,1:3)   = 'P','P',  'P','P',  'N','N'
bcvel(0:1,1:3,1) =  0.,0.,   0.,0.,   0.,0.
bcvel(0:1,1:3,2) =  0.,0.,   0.,0.,   0.,0.
bcvel(0:1,1:3,3) =  0.,0.,   0.,0.,   0.,0.
bcpre(0:1,1:3)   =  0.,0.,   0.,0.,   0.,0.
bforce(1:3) = 0., 0., 0.
is_forced(1:3) = T, F, F
velf(1:3) = 1., 0., 0.
dims(1:2) = 0, 0, ipencil_axis = 1
/
&cudecomp
cudecomp_t_comm_backend = 0, cudecomp_is_t_enable_nccl = T, cudecomp_is_t_enable_nvshmem = T
cudecomp_h_comm_backend = 0, cudecomp_is_h_enable_nccl = T, cudecomp_is_h_enable_nvshmem = T
/
&numerics
is_impdiff = F, is_impdiff_1d = F
is_poisson_dtdma = F
/
&other_options
is_debug = T, is_timing = T
/
&io
io_backend = 'mpiio'
/
NML
  (cd "$d" && mpirun --oversubscribe --bind-to none -np "$np" "$cans" >out.log 2>&1) || {
    echo "beside-cans.sh: CaNS failed, see its log:" >&2
    tail -20 "$d/out.log" >&2
    exit 1
  }
  python3 - "$d/out.log" "$((nx * ny * nz))" <<'PY'
import statistics, sys
lines = open(sys.argv[1]).read().split("\n")
t = [float(lines[i + 1].split()[0]) for i, l in enumerate(lines) if "Average, minimum" in l]
print(f"{statistics.median(t[3:]) * 1e9 / int(sys.argv[2]):.1f}")
PY
}

ours_run() { # grid threads -> ns per cell and step
  "$ours" bench --grid "$1" --threads "$2" | sed -n 's/^ns_per_cell_step=\([0-9.]*\).*/\1/p'
}

summary="$work/summary"
: >"$summary"
for g in "${grids[@]}"; do
  IFS=x read -r nx ny nz <<<"$g"
  for r in $(seq "$rounds"); do
    for t in 1 2; do
      c=$(cans_run "$nx" "$ny" "$nz" "$t")
      o=$(ours_run "$g" "$t")
      echo "round $r grid=$g width=$t cans_ns_per_cell_step=$c ours_ns_per_cell_step=$o"
      echo "$g $t $c $o" >>"$summary"
    done
  done
done
python3 - "$summary" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1]) if l.strip()]
for key in sorted({(r[0], r[1]) for r in rows}):
    c = statistics.median(float(r[2]) for r in rows if (r[0], r[1]) == key)
    o = statistics.median(float(r[3]) for r in rows if (r[0], r[1]) == key)
    print(f"grid={key[0]} width={key[1]} cans_median={c:.1f} ours_median={o:.1f} ratio={c / o:.2f}")
PY
