#!/usr/bin/env bash
# Installs the system packages the build and the tests need, if any is missing (Debian 12).
set -euo pipefail
# pulseaudio, pulseaudio-utils and libasound2-plugins give the microphone test a real default input;
# chromium renders the run report headless in the tests; python3-venv lets the tests install the
# independent MCAP reader (PyPI `mcap`); openssl makes the TLS test's certificates and iproute2
# the multi-host test's network namespaces.
packages=(libopencv-dev clang libclang-dev libasound2-dev pkg-config pulseaudio pulseaudio-utils libasound2-plugins chromium python3-venv openssl iproute2)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages: all present (${packages[*]})"
  exit 0
fi
echo "system packages: installing ${missing[*]}"
if [ "$(id -u)" -eq 0 ]; then sudo=""; elif command -v sudo >/dev/null; then sudo="sudo"; else
  echo "error: need root or sudo to install: ${missing[*]}" >&2; exit 1
fi
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
echo "system packages: installed ${missing[*]}"
