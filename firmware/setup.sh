#!/usr/bin/env bash
# Installs the firmware toolchain and the AVR simulator (Debian packages) when they are missing.
#
#   firmware/setup.sh                 install what is missing; fail if that is not possible (CI)
#   firmware/setup.sh --if-possible   the same, but only warn when not root / no apt-get
#                                     (a developer machine: the firmware tests then skip)
#   firmware/setup.sh --check         exit 0 when everything is installed, 1 if not (silent)
set -euo pipefail

PACKAGES=(gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1)
# One file per package that shows it is installed.
CHECKS=(/usr/bin/avr-gcc /usr/lib/avr/include/avr/io.h
        /usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h /usr/bin/simavr
        /usr/include/simavr/sim_avr.h /usr/lib/x86_64-linux-gnu/libsimavrparts.so.1)

strict=1
check_only=0
[[ "${1:-}" == "--if-possible" ]] && strict=0
[[ "${1:-}" == "--check" ]] && check_only=1

missing=()
for i in "${!PACKAGES[@]}"; do
    check=${CHECKS[$i]}
    # the library path is multiarch: accept it in any lib directory
    if [[ "$check" == *libsimavrparts.so.1 ]]; then
        compgen -G "/usr/lib/*/libsimavrparts.so.1" > /dev/null || missing+=("${PACKAGES[$i]}")
    elif [[ ! -e "$check" ]]; then
        missing+=("${PACKAGES[$i]}")
    fi
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
[[ $check_only -eq 1 ]] && exit 1

if [[ $(id -u) -ne 0 ]] || ! command -v apt-get > /dev/null; then
    echo "firmware/setup.sh: missing Debian packages: ${missing[*]}" >&2
    echo "  install them with: sudo apt-get install -y ${missing[*]}" >&2
    if [[ $strict -eq 1 ]]; then exit 1; fi
    echo "  (the firmware tests will be skipped)" >&2
    exit 0
fi
echo "firmware/setup.sh: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
if ! { apt-get update -q > /dev/null &&
        apt-get install -y -q -o DPkg::Lock::Timeout=600 --no-install-recommends \
            "${missing[@]}" > /dev/null; }; then
    echo "firmware/setup.sh: could not install ${missing[*]}" >&2
    if [[ $strict -eq 1 ]]; then exit 1; fi
    echo "  (the firmware tests will be skipped)" >&2
fi
