#!/usr/bin/env bash
# Builds bench/pinocchio/timing.cpp into target/pinocchio-timing against the
# `pin` wheel of target/venv (./test.sh makes it: libpinocchio and its headers
# under cmeel.prefix) and Debian's Eigen (apt-get install libeigen3-dev).
# g++ -O3 for generic x86-64; the definitions are those of Pinocchio's CMake
# targets (lib/cmake/pinocchio), so the algorithms come from the wheel's own
# compiled instantiations (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION).
set -euo pipefail
cd "$(dirname "$0")/../.."
prefix=$(echo target/venv/lib/python3*/site-packages/cmeel.prefix)
[ -d "$prefix/include/pinocchio" ] || { echo "build.sh: no Pinocchio under $prefix: run ./test.sh (or pip install pin==4.1.0 into target/venv) first" >&2; exit 1; }
[ -d /usr/include/eigen3 ] || { echo "build.sh: no Eigen: apt-get install libeigen3-dev" >&2; exit 1; }
c++ -O3 -DNDEBUG -std=c++17 -Wno-deprecated-declarations \
    -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS \
    -DBOOST_FUSION_INVOKE_MAX_ARITY=12 -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION -o target/pinocchio-timing bench/pinocchio/timing.cpp \
    -I"$prefix/include" -I/usr/include/eigen3 \
    -L"$prefix/lib" -Wl,-rpath,"$PWD/$prefix/lib" \
    -lpinocchio_default -lboost_serialization -lboost_filesystem
echo "target/pinocchio-timing"
