#!/usr/bin/env bash
# Install Raptor's runtime on the robot (Raspberry Pi OS / Debian, systemd, run as root):
#   - a system user "raptor" in group dialout (no login, no home),
#   - the project into a venv at /opt/raptor/venv,
#   - /etc/raptor/raptor.toml from systemd/raptor.toml (an existing one is kept),
#   - the udev rules (with the devices' serial numbers filled in) and the systemd unit,
# then checks the config, reloads udev and systemd and enables the service.
#
#   sudo tools/install-robot.sh --front-serial A1B2 --back-serial C3D4 --hedgehog-serial E5F6
#   tools/install-robot.sh --root /tmp/stage      # stage files under a directory only (no
#                                                 # users, venv, udev or systemd changes)
#   tools/install-robot.sh --list                 # serial numbers of connected tty devices
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
root=""
prefix="/opt/raptor"
front="" back="" hedgehog=""
enable=1

usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
die() { echo "install-robot.sh: $*" >&2; exit 2; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --root) root="${2:?--root needs a directory}"; shift 2 ;;
        --prefix) prefix="${2:?--prefix needs a directory}"; shift 2 ;;
        --front-serial) front="${2:?}"; shift 2 ;;
        --back-serial) back="${2:?}"; shift 2 ;;
        --hedgehog-serial) hedgehog="${2:?}"; shift 2 ;;
        --no-enable) enable=0; shift ;;
        --list)
            for dev in /dev/ttyACM* /dev/ttyUSB*; do
                [[ -e "$dev" ]] || continue
                echo "$dev: $(udevadm info --query=property --name="$dev" \
                    | grep -E '^ID_(VENDOR_ID|MODEL_ID|SERIAL_SHORT)=' | tr '\n' ' ')"
            done
            exit 0 ;;
        -h|--help) usage 0 ;;
        *) die "unknown option $1 (see --help)" ;;
    esac
done

for s in "$front" "$back" "$hedgehog"; do
    [[ "$s" =~ ^[A-Za-z0-9._-]*$ ]] || die "a serial number may contain only letters, digits, . _ -: '$s'"
done

stage() { install -D -m "$1" "$2" "$root$3"; }

rules="$(mktemp)"
trap 'rm -f "$rules"' EXIT
sed -e "s/ROBOCLAW-FRONT-SERIAL/${front:-ROBOCLAW-FRONT-SERIAL}/" \
    -e "s/ROBOCLAW-BACK-SERIAL/${back:-ROBOCLAW-BACK-SERIAL}/" \
    -e "s/HEDGEHOG-SERIAL/${hedgehog:-HEDGEHOG-SERIAL}/" \
    "$here/systemd/99-raptor-serial.rules" > "$rules"

stage 0644 "$rules" /etc/udev/rules.d/99-raptor-serial.rules
sed "s#/opt/raptor#$prefix#g" "$here/systemd/raptor.service" > "$rules.service"
stage 0644 "$rules.service" /etc/systemd/system/raptor.service
rm -f "$rules.service"
stage 0644 "$here/docs/runtime.md" /usr/share/doc/raptor/runtime.md
if [[ -e "$root/etc/raptor/raptor.toml" ]]; then
    echo "keeping the existing $root/etc/raptor/raptor.toml"
else
    stage 0640 "$here/systemd/raptor.toml" /etc/raptor/raptor.toml
fi

if [[ -n "$root" ]]; then
    echo "staged under $root"
    exit 0
fi

[[ $EUID -eq 0 ]] || die "run as root (or use --root DIR to stage files only)"
if [[ -z "$front" || -z "$back" || -z "$hedgehog" ]]; then
    echo "warning: not every serial number given; edit /etc/udev/rules.d/99-raptor-serial.rules" >&2
fi
id raptor >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin raptor
usermod -a -G dialout raptor
chgrp raptor /etc/raptor/raptor.toml
python3 -m venv "$prefix/venv"
"$prefix/venv/bin/pip" install --quiet "$here"
"$prefix/venv/bin/raptor" config check --no-devices /etc/raptor/raptor.toml
udevadm control --reload
udevadm trigger --subsystem-match=tty
systemctl daemon-reload
if [[ $enable -eq 1 ]]; then
    systemctl enable raptor.service
    echo "enabled; start with: systemctl start raptor"
fi
