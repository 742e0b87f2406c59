// The log marginal likelihood of the leveraged GP and its gradients (Eqs. 4 and 8 of the paper).
//
// For m outputs sharing one K:  L = sum_o [-1/2 y_o^T K^-1 y_o] - m/2 log|K| - n m/2 log(2 pi).
// dL/dtheta = 1/2 sum_o alpha_o^T dK alpha_o - m/2 tr(K^-1 dK),  alpha_o = K^-1 y_o.
// dK/dg_k is non-zero only in row and column k (v_j = dM(g_k, g_j)/dg_k B_kj), so
//   dL/dg_k = sum_o alpha_ok (v . alpha_o) - m sum_j (K^-1)_kj v_j,        Eq. (8)
// which needs K^-1 only where B is non-zero: all of it when dense, the sparse inverse subset on the
// sparse path, or a stochastic estimate from probe vectors.
#ifndef LEVGP_LIKELIHOOD_MARGINAL_LIKELIHOOD_H_
#define LEVGP_LIKELIHOOD_MARGINAL_LIKELIHOOD_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/likelihood/likelihood.h"
#include "levgp/likelihood/likelihood_options.h"
#include "levgp/likelihood/likelihood_queries.h"
#include "levgp/likelihood/memory_estimate.h"
#include "levgp/likelihood/probed_diagonal.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/linalg/factorization.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {

namespace internal {
class ProbeColourings;  // src/likelihood/probe_colourings.h
}  // namespace internal

/// The log marginal likelihood L of Eq. (4) at any leverage, with dL/dg (Eq. 8) and dL/dlog(theta).
/// Set up once per data set: new leverages re-factorise, new hyperparameters keep the symbolic
/// analysis unless the sparsity pattern of K changes.
class LEVGP_EXPORT MarginalLikelihood : public Likelihood {
 public:
  /// inputs n x d, outputs n x m (copied). Builds the kernel matrix, so it may throw std::bad_alloc
  /// or std::length_error on a problem too large for memory; call CheckMemory first (LeveragedGP
  /// does, and catches).
  MarginalLikelihood(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                     const Kernel& kernel, Modulation modulation,
                     const LikelihoodOptions& options = LikelihoodOptions());
  /// Over samples that live on the MPI ranks (io/rank_data.h's ReadCsvOnRanks): no process, this
  /// one included, holds the inputs or outputs; K is assembled and factorised by MUMPS on the
  /// ranks from their blocks, and the outputs minus `output_offset` (one per output; empty: 0)
  /// stay there. Needs solver kMumps and a compact kernel, and runs MUMPS at every size
  /// (mumps_min_samples does not apply: CHOLMOD would need the samples here). What needs the
  /// samples in this process fails with a message saying so: exact gradients (use
  /// GradientMethod::kStochastic), the local passes that read B here, kernel_matrix()'s points.
  MarginalLikelihood(const RankSamples& samples, const Kernel& kernel, Modulation modulation,
                     const LikelihoodOptions& options,
                     const Eigen::RowVectorXd& output_offset = Eigen::RowVectorXd());
  ~MarginalLikelihood() override;

  /// Replaces the hyperparameters. Keeps the symbolic analysis unless the pattern of K changed.
  /// Returns false (and keeps the previous kernel) when the kernel does not fit the storage chosen
  /// at construction (a non-compact kernel on the sparse path), is invalid, or building the pattern
  /// fails (out of memory, more non-zeros than an int index holds). Never throws.
  bool SetKernel(const Kernel& kernel, std::string* error = nullptr) override;

  /// Evaluates L at `leverage` (n values), with the requested gradients. Returns false with a
  /// message when K cannot be factorised even with jitter, or the result is not finite.
  bool Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                bool want_hyper_gradient, LikelihoodEvaluation* result,
                std::string* error) override;

  /// diag(K^-1) at the last successful Evaluate: the factorisation's exact one, or on MUMPS
  /// above probed_diagonal_above samples the probed estimate (never below 1 / K_ii, which
  /// (K^-1)_ii cannot be). NaN everywhere when should_stop interrupted it.
  Eigen::VectorXd InverseDiagonal() const;
  /// The sparse path's local predictive (NeighbourQuery, likelihood_queries.h) under the current
  /// kernel. On MUMPS, once K was factorised, each rank computes its own rows and only the
  /// answers travel; here otherwise, in parallel. False off the sparse path or for a query of the
  /// wrong size; NaN everywhere when should_stop interrupted it.
  bool ConditionOnNeighbours(const NeighbourQuery& query, NeighbourConditionals* result) const;
  /// NeighbourMedianQuery (likelihood_queries.h) answered on MUMPS's ranks, once K was factorised
  /// there: the robust start's local spread over samples that live on the ranks. False (with
  /// *error) elsewhere: a caller with the inputs here searches them itself.
  bool NeighbourMedians(const NeighbourMedianQuery& query, Eigen::VectorXd* medians,
                        std::string* error) const;
  /// The factorisation of the last successful Evaluate (solves for prediction).
  const Factorization& factorization() const { return *factorization_; }
  /// alpha = K^-1 Y of the last successful Evaluate (n x m). On MUMPS's sparse path it stays on
  /// the ranks (each its own rows) until asked for here; then it is gathered, once per
  /// factorisation.
  const Eigen::MatrixXd& alpha() const;
  /// One round of the flip search (BlockMoveQuery, likelihood_queries.h) at the binary leverages of
  /// the last successful Evaluate, on the sparse path: on MUMPS each rank scores its own rows from
  /// the alpha and diag(K^-1) it holds, and only the samples below query.below travel; here
  /// otherwise, in parallel. diag(K^-1) as InverseDiagonal gives it. False with *error off the
  /// sparse path, before an Evaluate, or when should_stop stopped it.
  bool ScoreBlockMoves(const BlockMoveQuery& query, BlockMoves* result, std::string* error) const;

  /// n x m; 0 x m when the samples live on the ranks.
  const Eigen::MatrixXd& outputs() const override { return outputs_; }
  /// n x d; 0 x d when the samples live on the ranks.
  const Eigen::MatrixXd& inputs() const override { return matrix_.inputs(); }
  int num_samples() const override { return num_samples_; }
  int num_outputs() const { return num_outputs_; }
  /// The pooled variance of the outputs given to the likelihood: squared deviations from each
  /// output's mean over (n - 1) m; 1 when n < 2 or it is not a positive number. Summed on the
  /// ranks when the samples live there.
  double OutputVariance() const;
  /// Whether the samples live on the MPI ranks (the RankSamples constructor), not here.
  bool samples_on_ranks() const { return rank_samples_.handle != 0; }
  /// Those samples (handle 0 when they are here), and the offset their outputs are taken minus.
  const RankSamples& rank_samples() const { return rank_samples_; }
  const Eigen::RowVectorXd& output_offset() const { return output_offset_; }
  const Kernel& kernel() const override { return matrix_.kernel(); }
  bool has_hyper_gradient() const override { return !is_full_scale(); }
  Modulation modulation() const { return modulation_; }
  /// CHOLMOD on a compact kernel's pattern.
  bool is_sparse() const { return matrix_.storage() == KernelMatrix::Storage::kSparse; }
  bool is_dense() const { return matrix_.storage() == KernelMatrix::Storage::kDense; }
  /// The full-scale approximation (low rank + tapered residual). Its leverage gradient is exact;
  /// hyperparameter gradients are not available (its hyperparameters are fitted by the exact GP on
  /// a subsample), and GradientMethod::kStochastic is treated as kExact.
  bool is_full_scale() const { return matrix_.storage() == KernelMatrix::Storage::kFullScale; }
  /// "dense", "cholmod", "full-scale", "mumps" or "full-scale-mumps" (the full-scale model with
  /// its sparse part on MUMPS).
  const char* solver_name() const;

  /// Full-scale storage: the predictive mean (q x m, outputs as given, no offset) and, when
  /// variance is not null, the latent variance at `test` points (g = 1) under the leverages of
  /// the last successful Evaluate. The variance is exact while test points x non-zeros of the
  /// factor stay below exact_budget (one sparse solve per test point, in batches: about ten
  /// seconds); beyond, its sparse term rho^T A^-1 rho comes from each test point's taper neighbours
  /// alone, which never gives less than the exact variance. Returns false (with *error) when
  /// nothing is factorised.
  bool FullScalePredict(const Eigen::MatrixXd& test, Eigen::MatrixXd* mean,
                        Eigen::VectorXd* variance, std::string* error,
                        double exact_budget = 4e10) const;
  const KernelMatrix& kernel_matrix() const { return matrix_; }
  const FactorizationStats& factorization_stats() const { return factorization_->stats(); }
  int evaluations() const { return evaluations_; }
  /// LikelihoodOptions::should_stop's answer (false when none is set; a throwing callback counts
  /// as true). Long passes over this likelihood poll it between batches.
  bool StopRequested() const override;
  /// Replaces LikelihoodOptions::should_stop (here and in the factorisation).
  void set_should_stop(std::function<bool()> should_stop);

 private:
  bool EvaluateUnguarded(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                         bool want_hyper_gradient, LikelihoodEvaluation* result,
                         std::string* error);
  bool FactorizeAt(const Eigen::VectorXd& leverage, double* jitter, std::string* error);
  /// K's diagonal at `leverage` without jitter (sparse path): M_ii B_ii + w2.
  Eigen::VectorXd SparseDiagonal(const Eigen::VectorXd& leverage) const;
  /// diag(K^-1) comes from probes (MUMPS above probed_diagonal_above), not the factorisation.
  bool ProbesInverseDiagonal() const;
  /// Whether K's rows live on the MUMPS ranks (assembled there), so that the probes' colouring and
  /// signs are made there too (DistributedFactorization::ColourRows).
  bool ProbesOnRanks() const;
  /// Makes that colouring once per analysis, probe distance and input scales.
  bool ColourRowsOnRanks(std::string* error) const;
  /// The factorisation's services on the ranks: K's rows live there (uses_mumps_ on the sparse
  /// path). Throws std::logic_error for a factorisation of this process.
  DistributedFactorization& Ranks() const;
  void ExactGradients(const Eigen::VectorXd& leverage, bool want_leverage, bool want_hyper,
                      LikelihoodEvaluation* result) const;
  void LocalSparseTerm(const SparseMatrix& rho, Eigen::VectorXd* term) const;
  void FullScaleLowRankGradient(const Eigen::VectorXd& leverage,
                                Eigen::VectorXd* leverage_gradient) const;
  bool StochasticGradients(const Eigen::VectorXd& leverage, bool want_leverage, bool want_hyper,
                           LikelihoodEvaluation* result, std::string* error) const;

  Eigen::MatrixXd outputs_;
  int num_samples_ = 0;
  int num_outputs_ = 0;
  Modulation modulation_;
  LikelihoodOptions options_;
  KernelMatrix matrix_;
  std::unique_ptr<Factorization> factorization_;
  bool analysed_ = false;
  /// MUMPS factorises K (a MumpsCholesky) or, full-scale, its sparse part (SolverType::kMumps).
  bool uses_mumps_ = false;
  SparseMatrix sparse_K_;
  /// The probed diagonal's colourings, here and on the ranks, kept between evaluations.
  std::unique_ptr<internal::ProbeColourings> colourings_;
  /// alpha_ is current only when alpha_here_; with alpha_on_ranks_ the last Evaluate left it on
  /// MUMPS's ranks (with Y, shared once per analysis: outputs_on_ranks_), and data_fit_ is sum Y o
  /// alpha from there.
  mutable Eigen::MatrixXd alpha_;
  mutable bool alpha_here_ = false;
  bool alpha_on_ranks_ = false;
  bool outputs_on_ranks_ = false;
  double data_fit_ = 0.0;
  Eigen::VectorXd factorized_leverage_;  ///< Leverage of the current factorisation (empty: none).
  double factorized_jitter_ = 0.0;
  int evaluations_ = 0;
  /// Why the kernel given to the constructor was refused (Evaluate then fails with it).
  std::string setup_error_;
  /// The samples on the ranks, and what their outputs are shifted by (samples_on_ranks()).
  RankSamples rank_samples_;
  Eigen::RowVectorXd output_offset_;
};

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_MARGINAL_LIKELIHOOD_H_
