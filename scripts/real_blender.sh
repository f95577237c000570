#!/usr/bin/env bash
# A real, windowed Blender for the UI tests: Debian unstable's Blender LTS in a root of its own,
# with a virtual display. What the bpy module cannot run (the panel as drawn, modal operators,
# timers, undo, `blender --command`) runs here.
#
#   scripts/real_blender.sh setup        build the root, or reuse it when it is complete
#   scripts/real_blender.sh run CMD...   run CMD in it: the checkout at the same path and working
#                                        directory, `blender` the real binary on PATH, DISPLAY set
#                                        to a virtual display, HOME a fresh folder of its own
#   scripts/real_blender.sh where        print the root's folder
#
# The root lives outside the checkout, in RIDEALONG_BLENDER_ROOT or
# ${XDG_CACHE_HOME:-$HOME/.cache}/ridealong/blender-sid. Every mount is made inside a private mount
# namespace (unshare -m) and goes away with the process: nothing stays mounted. It needs root
# (debootstrap, chroot, mounts) and Debian's package archive; where either is missing it says why
# in one line and exits 1.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
checkout="$(cd "$here/.." && pwd)"
root="${RIDEALONG_BLENDER_ROOT:-${XDG_CACHE_HOME:-${HOME:-/root}/.cache}/ridealong/blender-sid}"
suite="${RIDEALONG_BLENDER_SUITE:-sid}"
# What the root holds: Blender, the Python packages its bundled add-ons and our tests import, the
# display and the screenshot tools. A change to this list builds the root again.
packages="blender python3-numpy python3-cattr python3-requests python3-pytest xvfb xauth xdotool
imagemagick libgl1-mesa-dri mesa-utils fonts-dejavu-core python3-pip python3-pydantic python3-yaml"
# openjd-cli, to run the farm templates with the real binary as a Deadline Cloud worker would. The
# root's pip has no package index, so the host's pip fetches the wheels (pure Python, and one
# abi3 extension) for the root's Python and the root installs them from that folder; pydantic and
# PyYAML come from the archive above.
openjd="openjd-cli==0.8.0 openjd-model==0.13.0 openjd-sessions==0.13.0"
root_python="3.14"
stamp_text="suite=$suite packages=$(echo $packages) openjd=$(echo $openjd) python=$root_python"

die() {
	echo "real_blender.sh: $*" >&2
	exit 1
}

need_root() {
	[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot and mounts); run it as root, or skip the UI tests"
	command -v unshare >/dev/null || die "needs unshare (util-linux) for a private mount namespace"
	command -v chroot >/dev/null || die "needs chroot (coreutils)"
}

ready() {
	[ -x "$root/usr/bin/blender" ] && [ -f "$root/.ridealong-ready" ] &&
		[ "$(cat "$root/.ridealong-ready")" = "$stamp_text" ]
}

# Runs "$@" chrooted into DIR with /proc, /dev, /sys and the checkout bound, in a mount namespace of
# its own so that every mount ends with it.
in_root() {
	local dir="$1"
	shift
	unshare -m --propagation private -- /bin/bash -euc '
		dir="$1"; checkout="$2"; shift 2
		mount -t proc proc "$dir/proc"
		mount --rbind /dev "$dir/dev"
		mount --rbind /sys "$dir/sys"
		mkdir -p "$dir$checkout"
		mount --bind "$checkout" "$dir$checkout"
		cp -L /etc/resolv.conf "$dir/etc/resolv.conf" 2>/dev/null || true
		exec chroot "$dir" "$@"
	' in_root "$dir" "$checkout" "$@"
}

setup() {
	need_root
	if ready; then
		echo "real_blender.sh: reusing $root ($(in_root "$root" blender --version 2>/dev/null | head -1))"
		return 0
	fi
	if ! command -v debootstrap >/dev/null; then
		command -v apt-get >/dev/null || die "needs debootstrap, and there is no apt-get to install it"
		echo "real_blender.sh: installing debootstrap"
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap; } >/dev/null ||
			die "could not install debootstrap from the package archive"
	fi
	local work="$root.partial"
	rm -rf "$work"
	mkdir -p "$(dirname "$root")"
	echo "real_blender.sh: debootstrap $suite into $work (a few minutes, about 1.7 GB with Blender)"
	local log="$(dirname "$root")/debootstrap.log"
	# No mirror is named: debootstrap's default is Debian's own archive.
	if ! debootstrap --variant=minbase "$suite" "$work" >"$log" 2>&1; then
		tail -n 5 "$log" >&2
		die "debootstrap $suite failed (log: $log): is Debian's package archive reachable?"
	fi
	echo "real_blender.sh: installing $(echo $packages)"
	# The unstable archive's Release file may be past its Valid-Until date; its signature still holds.
	if ! in_root "$work" /usr/bin/env DEBIAN_FRONTEND=noninteractive /bin/sh -ec "
		apt-get -q -o Acquire::Check-Valid-Until=false update
		apt-get -q -y -o Acquire::Check-Valid-Until=false install --no-install-recommends $(echo $packages)
		apt-get clean
	" >>"$log" 2>&1; then
		tail -n 5 "$log" >&2
		die "installing Blender in the root failed (log: $log)"
	fi
	local have
	have="$(in_root "$work" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
	[ "$have" = "$root_python" ] || die "the root's Python is $have, not $root_python: update root_python in $0"
	echo "real_blender.sh: installing $(echo $openjd)"
	local host_python
	host_python="$(command -v python3 || true)"
	[ -n "$host_python" ] || die "needs python3 with pip on this machine to fetch openjd-cli for the root"
	mkdir -p "$work/opt/ridealong-wheels"
	# shellcheck disable=SC2086
	if ! "$host_python" -m pip download --quiet --no-deps --only-binary=:all: --implementation cp \
		--python-version "$root_python" --platform "manylinux_2_17_$(uname -m)" -d "$work/opt/ridealong-wheels" \
		$openjd >>"$log" 2>&1; then
		tail -n 3 "$log" >&2
		die "could not fetch $(echo $openjd) with pip (log: $log)"
	fi
	# shellcheck disable=SC2086
	if ! in_root "$work" python3 -m pip install --quiet --no-index --no-deps --break-system-packages \
		--find-links /opt/ridealong-wheels $openjd >>"$log" 2>&1; then
		tail -n 3 "$log" >&2
		die "installing openjd-cli in the root failed (log: $log)"
	fi
	in_root "$work" openjd --help >/dev/null 2>&1 || die "openjd does not run in the root (log: $log)"
	echo "$stamp_text" >"$work/.ridealong-ready"
	rm -rf "$root"
	mv "$work" "$root"
	echo "real_blender.sh: ready: $root ($(in_root "$root" blender --version 2>/dev/null | head -1))"
}

run() {
	need_root
	[ $# -gt 0 ] || die "usage: real_blender.sh run CMD [ARG...]"
	ready || die "no Blender root at $root: run 'scripts/real_blender.sh setup' first"
	case "$PWD/" in
	"$checkout"/*) ;;
	*) die "run it from inside the checkout ($checkout), not from $PWD" ;;
	esac
	# Xvfb picks a free display and writes its number to fd 3; a fresh HOME keeps Blender's
	# preferences and caches of one run from the next.
	in_root "$root" /bin/bash -euc '
		cwd="$1"; shift
		export HOME="$(mktemp -d -t ridealong-home.XXXXXX)"
		rundir="$(mktemp -d -t ridealong-x.XXXXXX)"
		Xvfb -displayfd 3 -screen 0 1600x1000x24 -nolisten tcp -noreset 3>"$rundir/display" \
			>"$rundir/xvfb.log" 2>&1 &
		xvfb=$!
		for _ in $(seq 100); do
			[ -s "$rundir/display" ] && break
			kill -0 "$xvfb" 2>/dev/null || { cat "$rundir/xvfb.log" >&2; echo "real_blender.sh: Xvfb did not start" >&2; exit 1; }
			sleep 0.1
		done
		[ -s "$rundir/display" ] || { echo "real_blender.sh: Xvfb gave no display in 10 s" >&2; exit 1; }
		export DISPLAY=":$(cat "$rundir/display")"
		export LIBGL_ALWAYS_SOFTWARE=1 PYTHONDONTWRITEBYTECODE=1
		cd "$cwd"
		set +e
		"$@"
		rc=$?
		kill "$xvfb" 2>/dev/null; wait "$xvfb" 2>/dev/null
		rm -rf "$HOME" "$rundir"
		exit $rc
	' run "$PWD" "$@"
}

case "${1:-}" in
setup) setup ;;
run)
	shift
	run "$@"
	;;
where) echo "$root" ;;
*)
	echo "usage: scripts/real_blender.sh setup | run CMD [ARG...] | where" >&2
	exit 2
	;;
esac
