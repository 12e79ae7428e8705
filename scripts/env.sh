# Sourced by the scripts: a target directory outside the clone is reused
# when one is there (CI machines keep it between runs); else ./target.
if [ -z "${CARGO_TARGET_DIR:-}" ] && [ -d /var/cache/vnav-target ]; then
  export CARGO_TARGET_DIR=/var/cache/vnav-target
fi
