#!/usr/bin/env bash
# Refreshes the vendored three.js files the 3-D viewer embeds (crates/ssdf-viz/assets/three/).
# They come from the npm registry (package `three`, MIT licence); the viewer page embeds them so
# it works offline from a single file. Run from the repository root; needs npm and network.
set -euo pipefail
VERSION="${1:-0.170.0}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd "$tmp" && npm pack "three@${VERSION}" >/dev/null && tar xzf "three-${VERSION}.tgz")
dst=crates/ssdf-viz/assets/three
cp "$tmp/package/build/three.module.min.js" "$dst/"
cp "$tmp/package/examples/jsm/controls/OrbitControls.js" "$dst/"
cp "$tmp/package/LICENSE" "$dst/LICENSE"
echo "$VERSION" > "$dst/VERSION"
(cd "$dst" && sha256sum three.module.min.js OrbitControls.js LICENSE > SHA256SUMS)
echo "vendored three@${VERSION} into $dst"
