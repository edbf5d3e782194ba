// The project version: `git describe --tags --always --dirty` of the source at build time
// (cmake/hasel_version.cmake), or "<project version>-nogit" outside a git checkout.
#pragma once

namespace hasel {
const char* version();
}  // namespace hasel
