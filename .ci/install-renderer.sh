#!/bin/sh
# Install Mesa's software Vulkan driver (lavapipe, Debian package mesa-vulkan-drivers)
# so the headless Rerun viewer of blocks/snapshot.py can render (tests/test_snapshot.py
# is skipped without it).  Quiet, and never fails: run it (sh .ci/install-renderer.sh)
# or source it from .ci/run.

posforce_install_renderer() {
    if dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
        return 0
    fi
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "install-renderer: no apt-get; snapshot tests will be skipped"
        return 0
    fi
    sudo_cmd=""
    if [ "$(id -u)" -ne 0 ]; then
        if command -v sudo >/dev/null 2>&1 && sudo -n true >/dev/null 2>&1; then
            sudo_cmd="sudo -n"
        else
            echo "install-renderer: not root; snapshot tests will be skipped" \
                "(install Debian's mesa-vulkan-drivers)"
            return 0
        fi
    fi
    if { $sudo_cmd apt-get update -qq &&
        DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq \
            --no-install-recommends mesa-vulkan-drivers; } >/dev/null 2>&1; then
        echo "install-renderer: installed mesa-vulkan-drivers"
    else
        echo "install-renderer: could not install mesa-vulkan-drivers; snapshot tests will be skipped"
    fi
    return 0
}

posforce_install_renderer
