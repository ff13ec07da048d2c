#!/usr/bin/env bash
# Build the swarmrt image (docker/Dockerfile) on this machine, and say how.
#
#   docker/build.sh [--base auto|registry|debootstrap] [--tag swarmrt:0.1.0] [--if-stale]
#                   [--mirror URL] [--suite bookworm] [--python PYTHON]
#
# base: registry     FROM python:3.11-slim, pulled from the registry docker is configured with;
#       debootstrap  FROM a Debian image made here from Debian's own packages (debootstrap
#                    --variant=minbase --include=python3,python3-venv SUITE, from MIRROR: by
#                    default the Debian mirror apt uses), `docker import`ed as
#                    swarmrt-base:SUITE-KEY — for machines that reach no container registry;
#       auto         (default) registry when python:3.11-slim is present or can be pulled,
#                    else debootstrap.
# Either way pip inside the build needs no network: the wheels of docker/requirements.txt (for
# the base image's Python and libc, `pip download --only-binary`) and swarmrt's own wheel are
# made on the host, with the host's pip and package index, into the build context.
#
# --if-stale: do nothing when TAG already holds these sources, dependencies and base (the
# image's label org.swarmrt.source: a hash of the build context's files, the base image's id
# and the names — project, version, tags — of the dependencies' wheels pip chose just now).
#
# Cache (outside the repository): the debootstrap root file system as a tarball in
# $SWARMRT_DOCKER_CACHE (default /var/cache/swarmrt-docker), named by a key of suite, mirror,
# variant and packages, checked against its sha256 before use and remade when older than
# $SWARMRT_BASE_MAX_AGE_DAYS (default 30) days. Needs root (debootstrap) and docker.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BASE_MODE=auto
TAG=swarmrt:0.1.0
IF_STALE=0
SUITE=bookworm
MIRROR=""
PYTHON="${PYTHON:-python3}"
REGISTRY_BASE=python:3.11-slim
INCLUDE=python3,python3-venv
VARIANT=minbase
CACHE="${SWARMRT_DOCKER_CACHE:-/var/cache/swarmrt-docker}"
MAX_AGE_DAYS="${SWARMRT_BASE_MAX_AGE_DAYS:-30}"
PULL_TIMEOUT_S="${SWARMRT_PULL_TIMEOUT_S:-30}"

die() { echo "build.sh: $*" >&2; exit 2; }
say() { echo "build.sh: $*" >&2; }

while [ $# -gt 0 ]; do
  case "$1" in
    --base) BASE_MODE="${2:?--base needs auto, registry or debootstrap}"; shift 2 ;;
    --tag) TAG="${2:?--tag needs a name}"; shift 2 ;;
    --if-stale) IF_STALE=1; shift ;;
    --suite) SUITE="${2:?--suite needs a Debian suite}"; shift 2 ;;
    --mirror) MIRROR="${2:?--mirror needs a URL}"; shift 2 ;;
    --python) PYTHON="${2:?--python needs an interpreter}"; shift 2 ;;
    -h|--help) awk 'NR > 1 && /^#/ {sub(/^# ?/, ""); print; next} NR > 1 {exit}' "$0"; exit 0 ;;
    *) die "unknown argument $1 (--help lists them)" ;;
  esac
done
case "$BASE_MODE" in auto|registry|debootstrap) ;; *) die "--base $BASE_MODE: use auto, registry or debootstrap" ;; esac
command -v docker >/dev/null || die "no docker client (Debian: apt-get install docker.io)"
docker info >/dev/null 2>&1 || die "no Docker engine answers \`docker info\` (start dockerd)"
"$PYTHON" -m pip --version >/dev/null 2>&1 || die "$PYTHON has no pip (--python PYTHON)"
# one build at a time on this machine (a second one then finds the image up to date: --if-stale)
if command -v flock >/dev/null; then
  exec 9>"${TMPDIR:-/tmp}/swarmrt-docker-build.lock"
  flock 9
fi

apt_mirror() {
  # the first Debian (not security) mirror of apt's sources, deb822 or one-line format
  local f u
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -f "$f" ] || continue
    u=$(awk '/^URIs:/ {for (i = 2; i <= NF; i++) if ($i !~ /security/) {print $i; exit}}' "$f")
    [ -n "$u" ] && { echo "$u"; return; }
  done
  for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$f" ] || continue
    u=$(awk '$1 == "deb" {for (i = 2; i <= NF; i++) if ($i ~ /^(http|https|file):/ && $i !~ /security/) {print $i; exit}}' "$f")
    [ -n "$u" ] && { echo "$u"; return; }
  done
  echo "build.sh: no Debian mirror in apt's sources (/etc/apt/sources.list*); pass --mirror URL" >&2
  return 1
}

image_exists() { docker image inspect "$1" >/dev/null 2>&1; }

debootstrap_base() {
  # prints the base image's name; builds it (or imports the cached tarball) when absent
  [ -n "$MIRROR" ] || MIRROR="$(apt_mirror)"
  local key name tarball
  key=$(printf '%s|%s|%s|%s' "$SUITE" "$MIRROR" "$VARIANT" "$INCLUDE" | sha256sum | cut -c1-12)
  name="swarmrt-base:$SUITE-$key"
  BASE_HOW="debootstrap ($SUITE, $VARIANT + $INCLUDE, from $MIRROR)"
  if image_exists "$name"; then
    say "base $name is present ($BASE_HOW)"
    echo "$name"; return
  fi
  tarball="$CACHE/debootstrap-$SUITE-$key.tar.gz"
  if [ -f "$tarball" ] && [ -f "$tarball.sha256" ] \
     && [ -z "$(find "$tarball" -mtime +"$MAX_AGE_DAYS")" ] \
     && (cd "$CACHE" && sha256sum --quiet -c "$(basename "$tarball").sha256"); then
    say "base from the cached root file system $tarball (sha256 checked)"
    BASE_HOW="$BASE_HOW, cached tarball"
  else
    command -v debootstrap >/dev/null || die "no debootstrap (Debian: apt-get install debootstrap)"
    [ "$(id -u)" = 0 ] || die "debootstrap needs root"
    local rootfs t0
    rootfs=$(mktemp -d /tmp/swarmrt-rootfs.XXXXXX)
    t0=$(date +%s)
    say "debootstrap --variant=$VARIANT --include=$INCLUDE $SUITE from $MIRROR (2–5 minutes)"
    if ! debootstrap --variant="$VARIANT" --include="$INCLUDE" "$SUITE" "$rootfs" "$MIRROR" \
         > "$rootfs.log" 2>&1; then
      tail -5 "$rootfs.log" >&2
      rm -rf "$rootfs" "$rootfs.log"
      die "debootstrap failed (log above)"
    fi
    # what a container never uses: downloaded packages, package lists, documentation
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/* \
           "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* \
           "$rootfs"/usr/share/locale/*
    mkdir -p "$CACHE"
    tar -C "$rootfs" -czf "$tarball.tmp" .
    (cd "$CACHE" && mv "$(basename "$tarball").tmp" "$(basename "$tarball")" \
       && sha256sum "$(basename "$tarball")" > "$(basename "$tarball").sha256")
    rm -rf "$rootfs" "$rootfs.log"
    say "debootstrap took $(( $(date +%s) - t0 )) s; root file system cached as $tarball"
  fi
  docker import --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change "LABEL org.swarmrt.base=\"$BASE_HOW\"" "$tarball" "$name" >/dev/null
  echo "$name"
}

T0=$(date +%s)
BASE_HOW=""
case "$BASE_MODE" in
  registry)
    image_exists "$REGISTRY_BASE" || docker pull -q "$REGISTRY_BASE" >/dev/null \
      || die "cannot pull $REGISTRY_BASE (no registry? --base debootstrap builds without one)"
    BASE="$REGISTRY_BASE"; BASE_HOW="registry ($REGISTRY_BASE)" ;;
  debootstrap)
    BASE=$(debootstrap_base) ;;
  auto)
    if image_exists "$REGISTRY_BASE" \
       || timeout "$PULL_TIMEOUT_S" docker pull -q "$REGISTRY_BASE" >/dev/null 2>&1; then
      BASE="$REGISTRY_BASE"; BASE_HOW="registry ($REGISTRY_BASE)"
    else
      say "$REGISTRY_BASE cannot be pulled here: the base comes from Debian's packages"
      BASE=$(debootstrap_base)
    fi ;;
esac
[ -n "$BASE_HOW" ] || BASE_HOW=$(docker image inspect -f '{{ index .Config.Labels "org.swarmrt.base" }}' "$BASE")

# --- the build context: only what the image is built from ---
CTX=$(mktemp -d /tmp/swarmrt-docker-ctx.XXXXXX)
trap 'rm -rf "$CTX" "$CTX.log"' EXIT
(cd "$ROOT" && tar -c --exclude=__pycache__ --exclude='*.pyc' \
   pyproject.toml README.md swarmrt agents topologies docker/Dockerfile docker/requirements.txt) \
  | tar -C "$CTX" -x
FILES=$(cd "$CTX" && find . -type f -print0 | sort -z | xargs -0 sha256sum)

# --- wheels for the base image's Python and libc, made on the host ---
PYINFO=$(docker run --rm --network none --entrypoint python3 "$BASE" -c \
  'import platform, sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}", platform.libc_ver()[1], platform.machine())') \
  || die "cannot run python3 in the base image $BASE"
read -r PYVER GLIBC ARCH <<< "$PYINFO"
[ -n "${GLIBC:-}" ] || die "the base image's Python reports no glibc version ($PYINFO)"
WH="$CTX/docker/wheelhouse"
mkdir -p "$WH"
say "wheels for Python $PYVER, glibc $GLIBC, $ARCH (host pip: $("$PYTHON" -m pip --version | cut -d' ' -f1-2))"
# every manylinux tag this glibc runs (pip expands none of manylinux_2_X by itself)
PLATFORMS=()
for minor in $(seq "${GLIBC#*.}" -1 5); do PLATFORMS+=(--platform "manylinux_2_${minor}_$ARCH"); done
PLATFORMS+=(--platform "manylinux2014_$ARCH" --platform "manylinux2010_$ARCH" --platform "manylinux1_$ARCH")
"$PYTHON" -m pip download -q --disable-pip-version-check --only-binary=:all: -d "$WH" \
  --python-version "$PYVER" --implementation cp --abi "cp${PYVER/./}" "${PLATFORMS[@]}" \
  -r "$CTX/docker/requirements.txt" > "$CTX.log" 2>&1 \
  || { tail -20 "$CTX.log" >&2; die "pip download of docker/requirements.txt failed (above)"; }
# what the image is made of: the sources, the base image, the dependencies' wheels (by name:
# project, version, tags)
SOURCE=$( { echo "$FILES"; docker image inspect -f '{{.Id}}' "$BASE"; ls "$WH" | sort; } \
          | sha256sum | cut -c1-16)
if [ "$IF_STALE" = 1 ] && image_exists "$TAG" \
   && [ "$(docker image inspect -f '{{ index .Config.Labels "org.swarmrt.source" }}' "$TAG")" = "$SOURCE" ]; then
  say "$TAG is up to date (sources, dependencies and base: $SOURCE; base $BASE: $BASE_HOW)"
  exit 0
fi
"$PYTHON" -m pip wheel -q --disable-pip-version-check --no-deps -w "$WH" "$CTX" > "$CTX.log" 2>&1 \
  || { tail -20 "$CTX.log" >&2; die "pip wheel of swarmrt failed (above)"; }
rm -rf "$CTX/build" "$CTX"/*.egg-info

# --- the image ---
say "docker build -f docker/Dockerfile --build-arg BASE=$BASE -t $TAG"
if ! docker build -f "$CTX/docker/Dockerfile" --build-arg "BASE=$BASE" \
     --label "org.swarmrt.source=$SOURCE" --label "org.swarmrt.base=$BASE_HOW" -t "$TAG" "$CTX" \
     > "$CTX.log" 2>&1; then
  tail -30 "$CTX.log" >&2
  die "docker build failed (the end of its output above)"
fi
# the images this tag held before (now untagged) and the build stage's go
docker image prune -f --filter "label=org.swarmrt.source" >/dev/null || true
docker image prune -f --filter "label=org.swarmrt.stage=build" >/dev/null || true
SIZE=$(docker image inspect -f '{{.Size}}' "$TAG")
say "built $TAG in $(( $(date +%s) - T0 )) s: $(( SIZE / 1000000 )) MB; base: $BASE_HOW"
