#!/usr/bin/env bash
# MuJoCo 2.2.2 built from Debian's own upstream source with AVX and -O3, cached;
# rmi links it instead of Debian's binary (built for baseline x86-64) when it is there.
#
#   bash scripts/build_mujoco.sh        # idempotent: returns at once when the build is cached
#   RMI_MUJOCO=debian bash scripts/setup.sh   # keep Debian's library (this script then does nothing)
#
# Sources come only from Debian's archive (`apt-get source --download-only`, each file checked
# against its signed Sources index by apt and here against the .dsc's SHA-256): MuJoCo's orig
# tarball and those of the five libraries it compiles in (lodepng, qhull, tinyxml2,
# tinyobjloader, libccd), handed to MuJoCo's CMake through FETCHCONTENT_SOURCE_DIR_*, so
# nothing is fetched from elsewhere. The public headers must equal Debian's
# /usr/include/mujoco byte for byte (the committed bindings are generated from those), or the
# build is refused. Flags are upstream's own: CMake's Release (-O3) and MuJoCo's
# MUJOCO_ENABLE_AVX (-mavx), not -march=native, so the library runs on any AVX machine and gives
# the same results on all of them (no FMA contraction).
#
# Prints the library folder on success; on any failure it says why and leaves Debian's
# library in use (exit 0: a slower MuJoCo is not a broken set-up), unless RMI_MUJOCO=avx
# asks for the build to be required.
set -euo pipefail

CACHE="${RMI_CACHE:-$HOME/.cache/rmi}"
VER="2.2.2"
OUT="$CACHE/mujoco-$VER-avx"
STAMP="$OUT/.rmi-build-v1"
log() { printf '[mujoco] %s\n' "$*" >&2; }
give_up() {
  log "$1; rmi keeps Debian's libmujoco $VER (set RMI_MUJOCO=debian to skip this build)"
  [ "${RMI_MUJOCO:-}" = avx ] && exit 1
  exit 0
}

[ "${RMI_MUJOCO:-}" = debian ] && exit 0
if [ -f "$STAMP" ] && [ -f "$OUT/lib/libmujoco.so.$VER" ]; then
  echo "$OUT/lib"
  exit 0
fi
grep -qw avx /proc/cpuinfo || give_up "this CPU has no AVX"
[ "$(uname -m)" = x86_64 ] || give_up "not an x86-64 machine"

SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
need=()
for p in cmake ninja-build g++ dpkg-dev; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if [ "${#need[@]}" -gt 0 ]; then
  log "installing build tools: ${need[*]}"
  $SUDO apt-get update -qq || give_up "apt-get update failed"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null \
    || give_up "could not install ${need[*]}"
fi

# A deb-src entry for the archive the binary packages come from (only if none exists).
if ! grep -rqs "^Types:.*deb-src\|^deb-src" /etc/apt/sources.list /etc/apt/sources.list.d/; then
  suite="$(. /etc/os-release && echo "${VERSION_CODENAME:-}")"
  [ -n "$suite" ] || give_up "cannot tell the Debian release from /etc/os-release"
  log "adding a deb-src entry for $suite (/etc/apt/sources.list.d/rmi-deb-src.sources)"
  printf 'Types: deb-src\nURIs: http://deb.debian.org/debian\nSuites: %s\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$suite" \
    | $SUDO tee /etc/apt/sources.list.d/rmi-deb-src.sources >/dev/null
  $SUDO apt-get update -qq || give_up "apt-get update failed after adding deb-src"
fi

SRC="$CACHE/mujoco-src"
mkdir -p "$SRC"
cd "$SRC"
PKGS=(mujoco lodepng qhull tinyxml2 tinyobjloader libccd)
for p in "${PKGS[@]}"; do
  if ! ls "$SRC"/"${p}"_*.orig.tar.* >/dev/null 2>&1; then
    log "fetching the Debian source of $p"
    # Debian's packaging tarballs are not all on the mirror (mujoco's gives 404); only the
    # upstream orig tarball is needed, so apt's exit status is not what decides.
    apt-get source --download-only "$p" >/dev/null 2>&1 || true
  fi
  orig="$(ls "$SRC"/"${p}"_*.orig.tar.* 2>/dev/null | head -1 || true)"
  dsc="$(ls "$SRC"/"${p}"_*.dsc 2>/dev/null | head -1 || true)"
  [ -n "$orig" ] && [ -n "$dsc" ] || give_up "apt-get source $p gave no orig tarball"
  want="$(awk '/^Checksums-Sha256:/{f=1;next} /^[^ ]/{f=0} f{print $1, $3}' "$dsc" | awk -v n="$(basename "$orig")" '$2==n{print $1}')"
  have="$(sha256sum "$orig" | cut -d' ' -f1)"
  [ -n "$want" ] && [ "$want" = "$have" ] || { rm -f "$orig"; give_up "$(basename "$orig") does not match its .dsc checksum (removed)"; }
done

WORK="$(mktemp -d "$CACHE/mujoco-build.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
for p in "${PKGS[@]}"; do
  mkdir -p "$WORK/$p"
  tar xf "$(ls "$SRC"/"${p}"_*.orig.tar.* | head -1)" -C "$WORK/$p" --strip-components=1
done
diff -rq "$WORK/mujoco/include/mujoco" /usr/include/mujoco >/dev/null \
  || give_up "the source's headers differ from /usr/include/mujoco (the committed bindings' ABI)"

log "building MuJoCo $VER with AVX and -O3 (a few minutes, once)"
if ! (cmake -S "$WORK/mujoco" -B "$WORK/build" -G Ninja \
      -DCMAKE_BUILD_TYPE=Release \
      -DMUJOCO_ENABLE_AVX=ON -DMUJOCO_ENABLE_AVX_INTRINSICS=ON \
      -DMUJOCO_BUILD_EXAMPLES=OFF -DMUJOCO_BUILD_SIMULATE=OFF -DMUJOCO_BUILD_TESTS=OFF \
      -DMUJOCO_TEST_PYTHON_UTIL=OFF -DBUILD_TESTING=OFF \
      -DFETCHCONTENT_FULLY_DISCONNECTED=ON \
      -DFETCHCONTENT_SOURCE_DIR_LODEPNG="$WORK/lodepng" \
      -DFETCHCONTENT_SOURCE_DIR_QHULL="$WORK/qhull" \
      -DFETCHCONTENT_SOURCE_DIR_TINYXML2="$WORK/tinyxml2" \
      -DFETCHCONTENT_SOURCE_DIR_TINYOBJLOADER="$WORK/tinyobjloader" \
      -DFETCHCONTENT_SOURCE_DIR_CCD="$WORK/libccd" \
      && cmake --build "$WORK/build" --target mujoco -j "$(nproc)") > "$WORK/build.log" 2>&1; then
  tail -20 "$WORK/build.log" >&2
  cp "$WORK/build.log" "$CACHE/mujoco-build-failed.log"
  give_up "the build failed (log: $CACHE/mujoco-build-failed.log)"
fi
lib="$WORK/build/lib/libmujoco.so.$VER"
[ -f "$lib" ] || give_up "the build produced no libmujoco.so.$VER"
objdump -p "$lib" | grep -q "SONAME *libmujoco.so.$VER" || give_up "the built library's SONAME is not libmujoco.so.$VER"
ymm="$(objdump -d "$lib" | grep -c ymm || true)"
[ "$ymm" -gt 0 ] || give_up "the built library has no AVX instruction"

rm -rf "$OUT.part" "$OUT"
mkdir -p "$OUT.part/lib"
cp "$lib" "$OUT.part/lib/"
ln -s "libmujoco.so.$VER" "$OUT.part/lib/libmujoco.so"
{
  echo "MuJoCo $VER from $(basename "$(ls "$SRC"/mujoco_*.orig.tar.*)") (sha256 $(sha256sum "$SRC"/mujoco_*.orig.tar.* | cut -d' ' -f1))"
  echo "compiler: $(g++ --version | head -1)"
  echo "flags: CMAKE_BUILD_TYPE=Release (-O3) MUJOCO_ENABLE_AVX=ON (-mavx); $ymm AVX (ymm) instructions"
} > "$OUT.part/BUILD-INFO"
touch "$OUT.part/.rmi-build-v1"
mv "$OUT.part" "$OUT"
log "built $OUT/lib/libmujoco.so.$VER ($ymm AVX instructions)"
echo "$OUT/lib"
