// Clang compatibility stopgap (fuzz build only). Under clang 14,
// libs/rl/sac.cc references nn::PolyakUpdate<float> by a mangled name that
// differs from the one every other caller and the explicit instantiation in
// libs/nn/optim.cc use (substitution S7_ instead of S6_ inside the
// dependent default argument of Eigen::Ref<const VectorXf>), so nothing
// that links Sac links. This defines that second name as a forwarder to
// the real instantiation (same parameter types, hence the same ABI).
// Remove once sac.cc and optim.cc agree under clang (e.g. PolyakUpdate
// defined in optim.h, or non-template float/double overloads).
#include <Eigen/Core>

#include "libs/nn/optim.h"

namespace cosafe::nn {

void ClangCompatPolyakUpdateFloat(const Eigen::Ref<const Eigen::VectorXf>& online,
                                  Eigen::Ref<Eigen::VectorXf> target, double tau) __asm__(
    "_ZN6cosafe2nn12PolyakUpdateIfEEvRKN5Eigen3RefIKNS2_6MatrixIT_Lin1ELi1ELi0ELin1ELi1EEELi0ENS2_"
    "8internal11conditionalIXsrS7_21IsVectorAtCompileTimeENS2_11InnerStrideILi1EEENS2_"
    "11OuterStrideILin1EEEE4typeEEENS3_IS6_Li0ESF_EEd");

void ClangCompatPolyakUpdateFloat(const Eigen::Ref<const Eigen::VectorXf>& online,
                                  Eigen::Ref<Eigen::VectorXf> target, double tau) {
  PolyakUpdate<float>(online, target, tau);
}

}  // namespace cosafe::nn
