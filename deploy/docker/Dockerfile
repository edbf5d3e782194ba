# The image every service of a generated compose file runs (deploy/compose/<name>/): Debian
# bookworm with the project's Debian packages (the list in tools/setup_common.sh, installed by the
# same function as ./run.sh does) and the same CMake build (RelWithDebInfo, build/), the source
# tree at /opt/hasel-rig (the services' working directory: the deployments' relative paths hold),
# the service executables and `hasel` on the PATH.
#
#   docker build -f deploy/docker/Dockerfile -t hasel-rig:latest .      (from the source root)
#
# Build context = the source root; .dockerignore keeps build trees and results out.
FROM debian:bookworm

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /opt/hasel-rig

# Packages first (a layer that survives source edits). HASEL_IMAGE=1: only what building and
# running needs (tools/setup_common.sh leaves the test-only packages out).
COPY tools/setup_common.sh tools/setup_common.sh
RUN HASEL_IMAGE=1 source tools/setup_common.sh && hasel_install_packages \
 && rm -rf /var/lib/apt/lists/*

COPY . .
RUN rm -rf build \
 && cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo \
 && cmake --build build -j "$(nproc)" --target hasel recorder reference_generator \
      sensor_acquisition controller amplifier_output plant_simulator \
 && for s in recorder reference_generator sensor_acquisition controller amplifier_output plant_simulator; do \
      ln -s "/opt/hasel-rig/build/services/$s/$s" "/usr/local/bin/$s"; \
    done \
 && ln -s /opt/hasel-rig/build/tools/hasel/hasel /usr/local/bin/hasel

# A compose service overrides this; alone, the image prints the deployments it can run.
CMD ["ls", "deploy/deployments"]
