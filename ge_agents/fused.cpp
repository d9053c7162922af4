// Fused float32 loops for the passes a Gaussian network makes over all of its widths (ge_agents/fused.py).
//
// Each loop computes what a chain of torch 2.13 CPU kernels computes, bit for bit, on a machine
// where torch runs its AVX2 kernels with one thread: it calls the functions those kernels call
// (MKL's VML for exp, log and sqrt, ATen's Vectorized<float> with SLEEF for log1p and sigmoid's
// exp, glibc's expf on sigmoid's scalar tail), splits each row into vector and scalar parts where
// they do, and rounds where they round: a kernel's products and sums are rounded apart, except
// addcmul's, which torch's build contracts into one fused multiply-add. Compiled with
// -ffp-contract=off so that the compiler adds no contraction of its own.
#include <ATen/cpu/vec/functional.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cmath>

using Vec = at::vec::Vectorized<float>;

extern "C" {
// torch links MKL's LP64 interface: 32-bit lengths, a 64-bit mode.
void vmsExp(int n, const float* a, float* r, long long mode);
void vmsLn(int n, const float* a, float* r, long long mode);
void vmsSqrt(int n, const float* a, float* r, long long mode);
}

namespace {

// ATen's vml.h calls VML with VML_HA | VML_FTZDAZ_OFF | VML_ERRMODE_IGNORE.
constexpr long long VML_MODE = 0x2 | 0x140000 | 0x100;
constexpr float SOFTPLUS_THRESHOLD = 20.0f;

// torch.sigmoid: vectors over the row's first multiple of two vector widths, scalars after.
void sigmoid_row(const float* in, float* out, long n) {
  const long vector_end = n / (2 * Vec::size()) * (2 * Vec::size());
  for (long i = 0; i < vector_end; i += Vec::size()) {
    Vec a = Vec(0.0f) - Vec::loadu(in + i);
    a = (a.exp() + Vec(1.0f)).reciprocal();
    a.store(out + i);
  }
  for (long i = vector_end; i < n; ++i) out[i] = 1.0f / (1.0f + std::exp(-in[i]));
}

}  // namespace

extern "C" {

// sigma = max(log1p(exp(min(rho, 20))), rho) and, unless variance is null, variance = sigma^2:
// torch.clamp, exp_, log1p_, torch.maximum and torch.square, row by row (rows of n floats,
// each `stride` floats after the last; the three arrays share the layout).
void ge_softplus(const float* rho, float* sigma, float* variance, long rows, long n, long stride) {
  for (long r = 0; r < rows; ++r) {
    const float* p = rho + r * stride;
    float* s = sigma + r * stride;
    for (long i = 0; i < n; ++i) s[i] = std::min(p[i], SOFTPLUS_THRESHOLD);
    vmsExp(n, s, s, VML_MODE);
    at::vec::map([](Vec x) { return x.log1p(); }, s, s, n);
    for (long i = 0; i < n; ++i) s[i] = std::max(s[i], p[i]);
    if (variance != nullptr) {
      float* v = variance + r * stride;
      for (long i = 0; i < n; ++i) v[i] = s[i] * s[i];
    }
  }
}

// The summands of -KL(q || p) per seed, into contiguous (rows, n) arrays: log(sigma) (torch.log)
// and, unless precision is null, (mu^2 + sigma^2) * precision (square, square, add, mul).
void ge_neg_kl_terms(const float* sigma, const float* loc, const float* precision,
                     float* log_terms, float* moment_terms, long rows, long n, long stride) {
  for (long r = 0; r < rows; ++r) {
    const float* s = sigma + r * stride;
    vmsLn(n, s, log_terms + r * n, VML_MODE);
    if (precision == nullptr) continue;
    const float* m = loc + r * stride;
    float* out = moment_terms + r * n;
    for (long i = 0; i < n; ++i) {
      const float second_moment = m[i] * m[i] + s[i] * s[i];
      out[i] = second_moment * precision[i];
    }
  }
}

// The end of a Gaussian network's gradient, row by row: unless weight is null, add weight times
// d(-KL)/d(mu, sigma) (addcmul_ of 1 / sigma, then, unless precision is null, of -mu precision
// and -sigma precision), then multiply the scales' gradient by d sigma / d rho = sigmoid(rho).
// weight[r * weight_stride] is row r's weight; scratch holds n floats.
void ge_kl_gradient(float* grad_loc, float* grad_scale, const float* sigma, const float* loc,
                    const float* rho, const float* precision, const float* weight,
                    long weight_stride, float* scratch, long rows, long n, long stride) {
  for (long r = 0; r < rows; ++r) {
    float* gs = grad_scale + r * stride;
    const float* s = sigma + r * stride;
    if (weight != nullptr) {
      const float w = weight[r * weight_stride];
      for (long i = 0; i < n; ++i) gs[i] = std::fma(1.0f / s[i], w, gs[i]);
      if (precision != nullptr) {
        float* gl = grad_loc + r * stride;
        const float* m = loc + r * stride;
        for (long i = 0; i < n; ++i) gl[i] = std::fma(-(m[i] * precision[i]), w, gl[i]);
        for (long i = 0; i < n; ++i) gs[i] = std::fma(-(s[i] * precision[i]), w, gs[i]);
      }
    }
    sigmoid_row(rho + r * stride, scratch, n);
    for (long i = 0; i < n; ++i) gs[i] *= scratch[i];
  }
}

// The end of a Gaussian layer's SAMPLE pass (local reparameterization), in place: std =
// sqrt(std) over all `rows * n` floats (torch's sqrt_), then mean = mean + std * eps (addcmul),
// row by row: mean and std hold rows of n floats back to back, eps rows of n floats `eps_stride`
// apart.
void ge_sample_outputs(float* mean, float* std, const float* eps, long rows, long n,
                       long eps_stride) {
  vmsSqrt(rows * n, std, std, VML_MODE);
  for (long r = 0; r < rows; ++r) {
    float* m = mean + r * n;
    const float* s = std + r * n;
    const float* e = eps + r * eps_stride;
    for (long i = 0; i < n; ++i) m[i] = std::fma(s[i], e[i], m[i]);
  }
}

}  // extern "C"
