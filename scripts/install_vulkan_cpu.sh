#!/usr/bin/env bash
# Optional: a CPU Vulkan driver (Mesa lavapipe >= 24.3) so that SAPIEN can render headless
# (videos on the sapien backend, and ManiSkill3's envs in `benchmark bench env-speed`, whose URDF
# loader needs a render device). Debian bookworm's own Mesa (22.3) is too old; bookworm-backports
# has 25.x. Needs root. Physics never needs this.
set -euo pipefail
. /etc/os-release
if [ "${VERSION_CODENAME:-}" = bookworm ]; then
  # The backports suite from the same mirror as the machine's own sources.
  src=/etc/apt/sources.list.d/debian.sources
  awk 'BEGIN{RS=""; ORS="\n\n"} NR==1' "$src" \
    | sed 's/^Suites:.*/Suites: bookworm-backports/' \
    > /etc/apt/sources.list.d/bookworm-backports.sources
  apt-get update -qq
  apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
else
  apt-get update -qq
  apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
fi
dpkg -s mesa-vulkan-drivers | grep '^Version'
