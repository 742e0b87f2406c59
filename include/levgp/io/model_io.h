// Saving and loading a fitted LeveragedGP as a JSON document.
//
// The file holds everything prediction needs: the kernel (type, hyperparameters by their short
// names, Wendland smoothness, ARD input scales), the modulation, the likelihood options that choose
// the solver, whether outputs are centred on their median, the training inputs, outputs (as given,
// uncentred) and leverages, and the names of the input and output columns. Doubles are written so
// that they read back bit for bit, and loading re-conditions the model on the stored data, so a
// loaded model predicts exactly what the saved one did.
//
// Layout (format_version 1):
//   { "format": "levgp-model", "format_version": 1,
//     "kernel": { "type": "se" | "matern" | "wendland", "hyperparameters": { "g2": .., "l2" |
//     "radius": .., "w2": .. },
//                 "smoothness": k, "input_scales": [..] },
//     "modulation": "smooth" | "linear", "centre_outputs": true | false (files before 24 December
//     2026: "center_outputs"),
//     "likelihood": { "solver": "auto", "dense_below": .., "max_sparse_density": .., "threads": ..
//     }, "input_columns": [..], "output_columns": [..], "training": { "n": n, "inputs": [[..] x n],
//     "outputs": [[..] x n], "leverage": [..] }, "description": ".." }
#ifndef LEVGP_IO_MODEL_IO_H_
#define LEVGP_IO_MODEL_IO_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/model/leveraged_gp.h"

namespace levgp {

/// What a model file records beyond the model itself.
struct LEVGP_EXPORT ModelMetadata {
  /// One name per input dimension, in the order of the model's input columns. Empty on save means
  /// "x1", "x2", ...
  std::vector<std::string> input_columns;
  /// One name per output; empty on save means "y1", "y2", ...
  std::vector<std::string> output_columns;
  /// Free text (how the model was made); optional.
  std::string description;
};

/// The format name and the only version this build reads and writes.
inline constexpr const char* kModelFormat = "levgp-model";
inline constexpr int kModelFormatVersion = 1;

/// Writes `model` (which must be conditioned: after Fit or Condition) and `meta` to `path`,
/// atomically (see WriteFileAtomically). Fails if the model is not conditioned or the column names
/// do not match its dimensions.
LEVGP_EXPORT bool SaveModel(const LeveragedGP& model, const ModelMetadata& meta,
                            const std::string& path, std::string* error);

/// SaveModel for a model fitted on samples that live on the MPI ranks (LeveragedGP's RankSamples
/// Fit; rank 0 calls it, the workers follow): the same document, which one process loads as any
/// other (its solver is "auto" there). Rank 0 writes it, atomically, receiving each rank's rows
/// in file order one rank at a time, so that no process holds all of the data even now.
LEVGP_EXPORT bool SaveModelFromRanks(const LeveragedGP& model, const ModelMetadata& meta,
                                     const std::string& path, std::string* error);

/// Reads a model file, rebuilds the kernel and options and re-conditions a new model on the stored
/// training data with the stored leverages (LeveragedGP::Condition). *model receives it on success
/// and is untouched on failure. Errors name the file: unreadable, corrupt or truncated JSON (with
/// the byte position of the parser), another format or format version ("FILE: format version 2 is
/// not supported (this levgp reads 1)"), missing or mistyped fields (named by their JSON path),
/// sizes that do not agree, invalid hyperparameters, and a failing Condition.
LEVGP_EXPORT bool LoadModel(const std::string& path, std::unique_ptr<LeveragedGP>* model,
                            ModelMetadata* meta, std::string* error);

/// LoadModel on a document already in memory; `path` only names it in error messages (the fuzzing
/// entry point). Same checks and errors as LoadModel.
LEVGP_EXPORT bool ParseModel(const std::string& text, const std::string& path,
                             std::unique_ptr<LeveragedGP>* model, ModelMetadata* meta,
                             std::string* error);

/// A fit in progress, as `levgp fit --checkpoint` writes it: the leverages and the kernel of the
/// latest completed step, and a fingerprint of the data they belong to, so that a resume on other
/// data is refused. Layout: { "format": "levgp-checkpoint", "format_version": 1,
/// "data_fingerprint": "DECIMAL", "stage": k, "search_stage": s, "kernel": {as in a model file},
/// "n": n, "leverage": [..] }.
struct LEVGP_EXPORT Checkpoint {
  Kernel kernel = Kernel::SquaredExponential(1.0, 1.0, 0.01);
  Eigen::VectorXd leverage;
  std::uint64_t data_fingerprint = 0;
  /// Leverage steps completed when it was written (informational).
  int stage = 0;
  /// The flip search's noise stage when written inside it, else -1 ("search_stage", optional in
  /// the file: checkpoints written before it resume at the first stage).
  int search_stage = -1;
};
inline constexpr const char* kCheckpointFormat = "levgp-checkpoint";
inline constexpr int kCheckpointFormatVersion = 1;

/// FNV-1a hash of the shapes and the bytes of the inputs and outputs.
LEVGP_EXPORT std::uint64_t DataFingerprint(const Eigen::MatrixXd& inputs,
                                           const Eigen::MatrixXd& outputs);
/// The same fingerprint of samples on the MPI ranks (rank 0 calls it, the workers follow), so
/// that a checkpoint written by a fit in one process resumes on the ranks and back.
LEVGP_EXPORT std::uint64_t DataFingerprint(const RankSamples& samples);
/// Writes *checkpoint atomically (WriteFileAtomically): a reader sees the old or the new one.
LEVGP_EXPORT bool SaveCheckpoint(const Checkpoint& checkpoint, const std::string& path,
                                 std::string* error);
/// Reads a checkpoint; errors name the file and the bad field. *checkpoint is unspecified on
/// failure.
LEVGP_EXPORT bool LoadCheckpoint(const std::string& path, Checkpoint* checkpoint,
                                 std::string* error);

}  // namespace levgp

#endif  // LEVGP_IO_MODEL_IO_H_
