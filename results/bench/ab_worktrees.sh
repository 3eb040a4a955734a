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
