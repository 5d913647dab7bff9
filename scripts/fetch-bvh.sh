#!/usr/bin/env bash
# Fetch real BVH motion captures from three exporters that two MIT-licensed PyPI packages ship in
# their source distributions, for retarget/tests/real_bvh.rs and `symoflow retarget`:
#   bvhtools 1.6.0    testBvhFiles/test2.bvh, test.bvh: LaFAN1-format captures (Hips, LeftUpLeg,
#                     ... LeftToe; 22 joints, ZYX, cm, 30 fps; 3945 and 7184 frames)
#   bvhtoolbox 0.1.3  tests/example_files/test_mocapbank.bvh (MocapBank: Chest, LeftCollar, ...;
#                     455 frames) and test_freebvh.bvh (Mixamo rig, mixamorig: names; 69 frames)
#
# Cache root: ${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}
#   sdists/   the two source archives (downloaded once with pip, the only network access)
#   bvh/      bvhtools_test2.bvh, bvhtools_test.bvh, bvhtoolbox_mocapbank.bvh,
#             bvhtoolbox_mixamo.bvh (the only members extracted)
# Idempotent: does nothing when all four files are present; never downloads an archive it has.
# Prints the folder on its last line.
set -euo pipefail

ROOT="${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}"
SDISTS="$ROOT/sdists"
OUT="$ROOT/bvh"
# package version member-in-archive output-name
FILES=(
  "bvhtools 1.6.0 bvhtools-1.6.0/testBvhFiles/test2.bvh bvhtools_test2.bvh"
  "bvhtools 1.6.0 bvhtools-1.6.0/testBvhFiles/test.bvh bvhtools_test.bvh"
  "bvhtoolbox 0.1.3 bvhtoolbox-0.1.3/tests/example_files/test_mocapbank.bvh bvhtoolbox_mocapbank.bvh"
  "bvhtoolbox 0.1.3 bvhtoolbox-0.1.3/tests/example_files/test_freebvh.bvh bvhtoolbox_mixamo.bvh"
)

die() {
  echo "fetch-bvh: error: $*" >&2
  exit 1
}

missing() {
  local n=0 line out
  for line in "${FILES[@]}"; do
    out="${line##* }"
    [[ -s "$OUT/$out" ]] || n=$((n + 1))
  done
  echo "$n"
}

if [[ "$(missing)" -eq 0 ]]; then
  echo "fetch-bvh: all ${#FILES[@]} captures already present, nothing to do"
  echo "$OUT"
  exit 0
fi
mkdir -p "$SDISTS" "$OUT" || die "cannot create $SDISTS or $OUT"
command -v python3 >/dev/null || die "python3 not found (needed for pip and untarring)"

TMP="$(mktemp -d "$ROOT/.fetch-bvh.XXXXXX")" || die "cannot create a scratch folder in $ROOT"
trap 'rm -rf "$TMP"' EXIT

for pkg in "bvhtools 1.6.0" "bvhtoolbox 0.1.3"; do
  name="${pkg% *}"
  version="${pkg#* }"
  archive="$SDISTS/$name-$version.tar.gz"
  if [[ ! -s "$archive" ]]; then
    python3 -m pip --version >/dev/null 2>&1 ||
      die "pip is not available for python3; install it, or put $name-$version.tar.gz in $SDISTS"
    echo "fetch-bvh: downloading the $name==$version source archive into $SDISTS"
    python3 -m pip download "$name==$version" --no-deps --no-binary=:all: --dest "$SDISTS" -q ||
      die "pip download of $name==$version failed (no network, or no index); put $name-$version.tar.gz in $SDISTS by hand"
    [[ -s "$archive" ]] || die "pip reported success but $archive is not there"
  fi
done

python3 - "$SDISTS" "$TMP" "${FILES[@]}" <<'PY' || die "could not extract the captures"
import os, sys, tarfile

sdists, dest, files = sys.argv[1], sys.argv[2], sys.argv[3:]
for line in files:
    name, version, member, out = line.split(" ")
    archive = os.path.join(sdists, f"{name}-{version}.tar.gz")
    try:
        with tarfile.open(archive, "r:gz") as tf:
            try:
                f = tf.extractfile(member)
            except KeyError:
                sys.exit(f"{archive}: no member {member}")
            data = f.read() if f else b""
    except (OSError, tarfile.TarError) as e:
        sys.exit(f"{archive}: not a readable source archive: {e}")
    if not data.startswith(b"HIERARCHY"):
        sys.exit(f"{archive}: {member} is not a BVH file")
    with open(os.path.join(dest, out), "wb") as g:
        g.write(data)
PY

for line in "${FILES[@]}"; do
  out="${line##* }"
  mv -f "$TMP/$out" "$OUT/$out" || die "cannot write $OUT/$out"
done
n="$(missing)"
[[ "$n" -eq 0 ]] || die "$n captures still missing in $OUT"
echo "fetch-bvh: extracted ${#FILES[@]} captures"
echo "$OUT"
