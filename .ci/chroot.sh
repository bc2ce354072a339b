#!/usr/bin/env bash
# Build (or reuse) a chroot of the *other* Debian release with Debian's FEniCSx in it, so that
# the test suite runs on both dolfinx 0.5.2 (bookworm) and 0.9.0 (trixie).
# Usage: .ci/chroot.sh SUITE DIR      (run as root)
#
# Cached: DIR/.fenicsx-drape-ready holds the suite and the package list it was built with; a chroot
# whose stamp matches is reused as is, any other DIR is rebuilt from scratch (debootstrap + apt).
# The package list is the Makefile's DEB_PKGS (`make print-deps`) plus the tools the CI needs.
set -euo pipefail
suite=${1:?usage: chroot.sh SUITE DIR}; dir=${2:?usage: chroot.sh SUITE DIR}
dir=$(realpath -m "$dir")
here=$(cd "$(dirname "$0")/.." && pwd)
[ "$(id -u)" = 0 ] || { echo "chroot: must run as root" >&2; exit 1; }

base_pkgs="make git ca-certificates"
deb_pkgs=$(make -s -C "$here" --no-print-directory print-deps)
pkgs=$(echo $base_pkgs $deb_pkgs | tr ' ' '\n' | sort -u | tr '\n' ' ')
stamp="$dir/.fenicsx-drape-ready"
want="suite=$suite packages=$pkgs"

mkdir -p "$(dirname "$dir")"
exec 9>"$dir.lock"                           # one builder at a time; a second caller waits
flock 9

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  echo "chroot: reusing $dir ($suite)"
  exit 0
fi

# never rm -rf a tree that still has /proc, /dev or /sys bound into it
if awk -v d="$dir" '$2 == d || index($2, d "/") == 1 {found=1} END {exit !found}' /proc/mounts; then
  echo "chroot: $dir has mounts inside, refusing to rebuild it:" >&2
  awk -v d="$dir" '$2 == d || index($2, d "/") == 1 {print "  " $2}' /proc/mounts >&2
  exit 1
fi

start=$(date +%s)
if [ -f "$stamp" ]; then echo "chroot: package list or suite changed, rebuilding $dir"; fi
command -v debootstrap >/dev/null || {
  echo "chroot: installing debootstrap on the host"
  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap
}
rm -rf "$dir"; mkdir -p "$dir"
echo "chroot: debootstrap $suite into $dir (log $dir.debootstrap.log)"
debootstrap --variant=minbase "$suite" "$dir" > "$dir.debootstrap.log" 2>&1 \
  || { tail -20 "$dir.debootstrap.log"; exit 1; }
echo "chroot: apt-get install $pkgs(log $dir.apt.log)"
chroot "$dir" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root DEBIAN_FRONTEND=noninteractive \
  /bin/sh -c "apt-get update -q && apt-get install -y -q --no-install-recommends $pkgs && apt-get clean" \
  > "$dir.apt.log" 2>&1 < /dev/null || { tail -20 "$dir.apt.log"; exit 1; }
echo "$want" > "$stamp"
echo "chroot: $suite ready in $(( $(date +%s) - start )) s"
