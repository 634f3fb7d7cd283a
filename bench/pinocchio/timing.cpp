// Pinocchio's own timings of the algorithms this project writes for URDF
// robots, for the bench binary `urdf_dynamics`, which runs this program
// between its own timings of the same URDF so that both are measured in the
// same run. Built by bench/pinocchio/build.sh against the `pin` wheel's
// libpinocchio and headers (Eigen from Debian's libeigen3-dev).
//
//   pinocchio-timing MODEL BATCH BATCHES
//
// MODEL is the model Pinocchio built from the URDF, saved by its Python
// binding (`pinocchio.buildModelFromUrdf(urdf).saveToBinary(MODEL)`): the
// wheel ships the URDF parser compiled into the binding but not the urdfdom
// headers its C++ needs.
//
// prints one line per algorithm, "NAME NS", NS the median over BATCHES
// batches of the mean time per call, each batch BATCH calls cycling over 64
// random states (uniform in [-1, 1), the generator of tests/tests/pinocchio.rs).
#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

namespace {

struct Lcg {
  std::uint64_t state;
  double next() {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return double(state >> 11) / double(1ULL << 53) * 2.0 - 1.0;
  }
};

template <typename F>
double median_ns(F call, int batch, int batches) {
  for (int i = 0; i < batch; ++i) call(i);  // warm-up
  std::vector<double> times;
  times.reserve(batches);
  for (int b = 0; b < batches; ++b) {
    auto start = std::chrono::steady_clock::now();
    for (int i = 0; i < batch; ++i) call(i);
    std::chrono::duration<double, std::nano> took = std::chrono::steady_clock::now() - start;
    times.push_back(took.count() / batch);
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s MODEL BATCH BATCHES\n", argv[0]);
    return 2;
  }
  const int batch = std::atoi(argv[2]);
  const int batches = std::atoi(argv[3]);
  if (batch <= 0 || batches <= 0) {
    std::fprintf(stderr, "pinocchio-timing: BATCH and BATCHES must be positive\n");
    return 2;
  }
  pinocchio::Model model;
  try {
    model.loadFromBinary(argv[1]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pinocchio-timing: %s: %s\n", argv[1], e.what());
    return 2;
  }
  pinocchio::Data data(model);
  constexpr int kStates = 64;
  Lcg rng{5};
  std::vector<Eigen::VectorXd> q(kStates), v(kStates), a(kStates), tau(kStates);
  for (int s = 0; s < kStates; ++s) {
    q[s].resize(model.nq);
    v[s].resize(model.nv);
    a[s].resize(model.nv);
    tau[s].resize(model.nv);
    for (int i = 0; i < model.nq; ++i) q[s][i] = rng.next();
    for (int i = 0; i < model.nv; ++i) v[s][i] = rng.next();
    for (int i = 0; i < model.nv; ++i) a[s][i] = rng.next();
    for (int i = 0; i < model.nv; ++i) tau[s][i] = rng.next();
  }
  double sink = 0.0;
  auto at = [](int i) { return i % kStates; };
  std::printf("nv %d\n", model.nv);
  std::printf("crba %.1f\n", median_ns([&](int i) {
    sink += pinocchio::crba(model, data, q[at(i)])(0, 0);
  }, batch, batches));
  std::printf("nonlinear_effects %.1f\n", median_ns([&](int i) {
    sink += pinocchio::nonLinearEffects(model, data, q[at(i)], v[at(i)])[0];
  }, batch, batches));
  std::printf("gravity %.1f\n", median_ns([&](int i) {
    sink += pinocchio::computeGeneralizedGravity(model, data, q[at(i)])[0];
  }, batch, batches));
  std::printf("rnea %.1f\n", median_ns([&](int i) {
    sink += pinocchio::rnea(model, data, q[at(i)], v[at(i)], a[at(i)])[0];
  }, batch, batches));
  std::printf("rnea_derivatives %.1f\n", median_ns([&](int i) {
    pinocchio::computeRNEADerivatives(model, data, q[at(i)], v[at(i)], a[at(i)]);
    sink += data.dtau_dq(0, 0);
  }, batch, batches));
  std::printf("aba %.1f\n", median_ns([&](int i) {
    sink += pinocchio::aba(model, data, q[at(i)], v[at(i)], tau[at(i)])[0];
  }, batch, batches));
  // Keeps the calls from being optimised away.
  std::fprintf(stderr, "checksum %g\n", sink);
  return 0;
}
