#!/usr/bin/env bash
# Installs the system packages the build and the tests need, if any is missing (Debian 12).
set -euo pipefail
# rustfmt and clippy check the tree in `make test`.
for component in rustfmt clippy; do
  if ! rustup component list --installed 2>/dev/null | grep -q "^$component"; then
    command -v rustup >/dev/null && rustup component add "$component"
  fi
done
# pulseaudio, pulseaudio-utils and libasound2-plugins give the microphone test a real default input;
# chromium renders the run report headless in the tests; python3-venv lets the tests install the
# independent MCAP reader (PyPI `mcap`); openssl makes the TLS test's certificates and iproute2
# the multi-host test's network namespaces.
packages=(libopencv-dev clang libclang-dev libasound2-dev pkg-config pulseaudio pulseaudio-utils libasound2-plugins chromium python3-venv openssl iproute2)
# fluidsynth and the FluidR3 sound font render the analysis' second-source test recordings (real
# instrument samples); installed without their recommends (a Qt front end).
bare=(fluidsynth fluid-soundfont-gm)
missing_of() {
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || echo "$p"
  done
}
mapfile -t missing < <(missing_of "${packages[@]}")
mapfile -t missing_bare < <(missing_of "${bare[@]}")
if [ ${#missing[@]} -eq 0 ] && [ ${#missing_bare[@]} -eq 0 ]; then
  echo "system packages: all present (${packages[*]} ${bare[*]})"
  exit 0
fi
echo "system packages: installing ${missing[*]} ${missing_bare[*]}"
if [ "$(id -u)" -eq 0 ]; then sudo=""; elif command -v sudo >/dev/null; then sudo="sudo"; else
  echo "error: need root or sudo to install: ${missing[*]} ${missing_bare[*]}" >&2; exit 1
fi
$sudo apt-get update -qq
if [ ${#missing[@]} -gt 0 ]; then
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi
if [ ${#missing_bare[@]} -gt 0 ]; then
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing_bare[@]}" >/dev/null
fi
echo "system packages: installed ${missing[*]} ${missing_bare[*]}"
