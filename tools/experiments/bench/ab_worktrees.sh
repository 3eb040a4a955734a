# Sourced by the A/B scripts here (train_step_ab.sh, step_ab.sh, matmul_shapes_ab.sh): a
# temporary folder `$tmp` for the worktrees `$tmp/base` and `$tmp/new` and their one
# target directory, removed on exit, and PAUSE="PID ..." (a negative PID: its process
# group; e.g. a background training run) stopped by `pause_others` while the benches run
# and continued on exit, so that the benches run alone but the builds do not hold those up.
tmp=$(mktemp -d)
cleanup() {
  for name in base new; do
    [ -d "$tmp/$name" ] && git worktree remove --force "$tmp/$name"
  done
  rm -rf "$tmp"
}
resume_paused() {
  [ -n "${PAUSE:-}" ] && kill -CONT -- $PAUSE 2>/dev/null || true
}
pause_others() {
  [ -n "${PAUSE:-}" ] && kill -STOP -- $PAUSE 2>/dev/null || true
}
trap 'resume_paused; cleanup' EXIT
# engine_pair BASE NEW ARTIFACT CARGO_BUILD_ARGS...: NEW's tree twice, once with BASE's
# engine (oswm-infer), so both sides are measured by the same bench code; each built with
# `cargo build -q --release CARGO_BUILD_ARGS`, its target/release/ARTIFACT copied to
# `$tmp/bin-base` and `$tmp/bin-new`.
engine_pair() {
  local base=$1 new=$2 artifact=$3
  shift 3
  for name in base new; do
    git worktree add --quiet --detach "$tmp/$name" "$new"
    [ "$name" = base ] && git -C "$tmp/$name" checkout --quiet "$base" -- oswm-infer
    (cd "$tmp/$name" && CARGO_TARGET_DIR="$tmp/target" cargo build -q --release "$@" 2>/dev/null)
    cp "$tmp/target/release/$artifact" "$tmp/bin-$name"
  done
}
# ab_header BASE NEW ROUNDS: the first lines of an engine A/B's output.
ab_header() {
  echo "# oswm-infer of $(git rev-parse --short "$1") (base) against $(git rev-parse --short "$2") (new), $3 rounds;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), one thread"
}
