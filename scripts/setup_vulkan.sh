#!/usr/bin/env bash
# Installs a Vulkan driver that SAPIEN 3 can render with on the CPU (Mesa lavapipe >= 24.3).
# Debian 12 ships Mesa 22.3, whose lavapipe SAPIEN rejects ("failed to find a rendering device"),
# so libvulkan1 and mesa-vulkan-drivers come from bookworm-backports. The backports source is
# derived from the machine's own Debian source file, so no mirror host is written here.
# Idempotent: does nothing where a capable driver is already installed.
set -euo pipefail

need_major=24; need_minor=3
sources=/etc/apt/sources.list.d/debian.sources
backports=/etc/apt/sources.list.d/aot-bookworm-backports.sources

mesa_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null) || return 1
  dpkg --compare-versions "$v" ge "${need_major}.${need_minor}" && dpkg -s libvulkan1 >/dev/null 2>&1
}

if ls /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json >/dev/null 2>&1 \
   && dpkg -s libvulkan1 >/dev/null 2>&1; then
  echo "setup_vulkan: NVIDIA Vulkan driver present, skipping Mesa."; exit 0
fi
if mesa_ok; then
  echo "setup_vulkan: mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers) already installed."; exit 0
fi
if ! grep -qs bookworm /etc/os-release; then
  echo "setup_vulkan: not Debian 12 (bookworm); install Mesa >= ${need_major}.${need_minor} (libvulkan1, mesa-vulkan-drivers) yourself." >&2
  exit 1
fi

SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
if [ ! -f "$backports" ]; then
  if [ -f "$sources" ]; then
    # Take the first deb822 stanza that serves the plain 'bookworm' suite and retarget it.
    $SUDO awk -v RS= -v ORS='\n\n' '/Suites:[^\n]*bookworm( |$|\n)/ && !done {
        sub(/Suites:[^\n]*/, "Suites: bookworm-backports"); print; done=1 }' "$sources" \
      | $SUDO tee "$backports" >/dev/null
  elif [ -f /etc/apt/sources.list ]; then
    grep -E '^deb .* bookworm( |$)' /etc/apt/sources.list | head -n1 \
      | sed -E 's/ bookworm( |$)/ bookworm-backports\1/' | $SUDO tee "${backports%.sources}.list" >/dev/null
  fi
  if [ ! -s "$backports" ] && [ ! -s "${backports%.sources}.list" ]; then
    echo "setup_vulkan: found no Debian bookworm apt source to derive backports from." >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq -t bookworm-backports libvulkan1 mesa-vulkan-drivers >/dev/null
mesa_ok || { echo "setup_vulkan: Mesa is still older than ${need_major}.${need_minor}." >&2; exit 1; }
echo "setup_vulkan: installed mesa-vulkan-drivers $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)."
