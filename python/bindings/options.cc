#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "bindings/bindings.h"
#include "bindings/helpers.h"
#include "levgp/levgp.h"

namespace py = pybind11;

namespace levgp {
namespace python {
namespace {

using Options = LeveragedGP::Options;

FitMethod ParseMethod(const std::string& t) {
  return ParseEnum<FitMethod>(t, "method", "binary, proximal or none");
}
Regularizer ParseRegularizer(const std::string& t) {
  return ParseEnum<Regularizer>(t, "regularizer", "l1, l2 or none");
}
StartRule ParseStart(const std::string& t) {
  return ParseEnum<StartRule>(t, "start rule", "residual, jitter or given");
}

Options MakeOptions(const py::kwargs& kwargs) {
  Options options;
  ApplyOptionKeywords(&options, kwargs);
  return options;
}

// Options' properties by what they tune. DefineOptions adds the groups in this order, which is
// the order Options.__dict__ keeps.
void AddFitProperties(py::class_<Options>& options) {
  options
      .def_property(
          "modulation", [](const Options& o) { return std::string(ToString(o.modulation)); },
          [](Options& o, const std::string& t) { o.modulation = ParseModulation(t); },
          "'smooth' (Eq. 2, default) or 'linear' (Eq. 1).")
      .def_property(
          "method", [](const Options& o) { return std::string(ToString(o.method)); },
          [](Options& o, const std::string& t) { o.method = ParseMethod(t); },
          "'binary' (flip search, default), 'proximal' (the paper's PLM, Eq. 11) or 'none' "
          "(the plain GP: leverages fixed at 1, hyperparameters by maximum likelihood on all "
          "samples).")
      .def_property(
          "regularizer",
          [](const Options& o) { return std::string(ToString(o.optimizer.regularizer)); },
          [](Options& o, const std::string& t) { o.optimizer.regularizer = ParseRegularizer(t); },
          "'l1' (the paper's), 'l2' or 'none' (proximal method).")
      .def_property(
          "lambda_",
          [](const Options& o) {
            return o.method == FitMethod::kBinary ? o.binary.lambda : o.optimizer.lambda;
          },
          [](Options& o, double v) { o.optimizer.lambda = o.binary.lambda = v; },
          "Regulariser weight (a log-likelihood gain per flagged sample); sets both methods'.")
      .def_property(
          "start", [](const Options& o) { return std::string(ToString(o.start)); },
          [](Options& o, const std::string& t) { o.start = ParseStart(t); },
          "'residual' (default), 'jitter' or 'given' (fit's initial_leverage).")
      .def_readwrite("start_threshold", &Options::start_threshold)
      .def_readwrite("start_jitter", &Options::start_jitter)
      .def_readwrite("seed", &Options::seed)
      .def_readwrite("center_outputs", &Options::center_outputs)
      .def_property(
          "mean", [](const Options& o) { return std::string(ToString(o.mean)); },
          [](Options& o, const std::string& t) {
            o.mean = ParseEnum<MeanFunction>(t, "mean", "constant or linear");
          },
          "'constant' (each output's median, default) or 'linear' (a plane in the inputs by "
          "least absolute deviations; the GP models what it leaves).")
      .def_property(
          "output_scale", [](const Options& o) { return std::string(ToString(o.output_scale)); },
          [](Options& o, const std::string& t) {
            o.output_scale =
                ParseEnum<OutputScale>(t, "output_scale", "robust, standard or shared");
          },
          "With several outputs: 'robust' (default; each output its own scale, 1.4826 MAD), "
          "'standard' (mean and standard deviation, scikit-learn's normalize_y) or 'shared'.")
      .def_readwrite("fit_hyperparameters", &Options::fit_hyperparameters)
      .def_readwrite("max_alternations", &Options::max_alternations)
      .def_readwrite("alternation_tolerance", &Options::alternation_tolerance)
      .def_readwrite("groups", &Options::groups, "One group id per sample (tied leverages).");
}

void AddRobustStartProperties(py::class_<Options>& options) {
  options
      .def_readwrite("robust_start", &Options::robust_start,
                     "Fitted hyperparameters from RobustStart (trimmed maximum likelihood; "
                     "default) instead of maximum likelihood on all samples.")
      .def_readwrite("robust_search", &Options::robust_search,
                     "Refine the robust start's flags by the binary flip search.")
      .def_property(
          "flag_threshold", [](const Options& o) { return o.robust.flag_threshold; },
          [](Options& o, double v) { o.robust.flag_threshold = v; },
          "Robust standard deviations beyond which the robust start flags a sample (4.81: a "
          "Student-t clean law of 8 degrees of freedom at a false-alarm rate of 1e-3).")
      .def_property(
          "final_refit", [](const Options& o) { return o.robust.final_refit; },
          [](Options& o, bool v) { o.robust.final_refit = v; },
          "Refit the kernel on the final inliers alone and recompute the flags (default True).")
      .def_property(
          "block_neighbours", [](const Options& o) { return o.robust.block_neighbours; },
          [](Options& o, int v) { o.robust.block_neighbours = v; },
          "Nearest inliers left out with each sample for its block residual (20; 0: off).")
      .def_property(
          "kernel_candidates",
          [](const Options& o) {
            std::vector<std::string> names;
            for (const Kernel& k : o.robust.kernel_candidates) names.push_back(k.Name());
            return names;
          },
          [](Options& o, const std::vector<std::string>& names) {
            o.robust.kernel_candidates.clear();
            for (const std::string& name : names) {
              KernelType type;
              int smoothness;
              ParseKernelName(name, &type, &smoothness);
              o.robust.kernel_candidates.push_back(Kernel::Of(type, 1.0, 1.0, 1.0, smoothness));
            }
          },
          "Kernels (names) the robust start compares with its own on its inliers, keeping the "
          "likeliest; `levgp fit --kernel auto` uses matern12, matern32, matern52.")
      .def_property(
          "fixed", [](const Options& o) { return o.hyperparameter_fit.fixed; },
          [](Options& o, const std::vector<std::string>& v) { o.hyperparameter_fit.fixed = v; },
          "Hyperparameters (short names) held fixed when fit_hyperparameters.");
}

void AddSolverProperties(py::class_<Options>& options) {
  options
      .def_property(
          "solver", [](const Options& o) { return std::string(ToString(o.likelihood.solver)); },
          [](Options& o, const std::string& t) { o.likelihood.solver = ParseSolver(t); },
          "'auto' (default: se, matern dense up to full_scale_above samples, beyond it vecchia, or "
          "full-scale with groups), "
          "'dense', 'cholmod', 'full-scale' or 'vecchia' (nearest neighbours).")
      .def_property(
          "inducing_points",
          [](const Options& o) { return o.likelihood.full_scale.inducing_points; },
          [](Options& o, int v) { o.likelihood.full_scale.inducing_points = v; },
          "Full-scale approximation: inducing points of the low rank (400).")
      .def_property(
          "taper_neighbours",
          [](const Options& o) { return o.likelihood.full_scale.taper_neighbours; },
          [](Options& o, double v) { o.likelihood.full_scale.taper_neighbours = v; },
          "Full-scale approximation: mean neighbours inside the taper (50).")
      .def_property(
          "neighbours", [](const Options& o) { return o.likelihood.vecchia.neighbours; },
          [](Options& o, int v) { o.likelihood.vecchia.neighbours = v; },
          "solver 'vecchia': earlier samples each sample is conditioned on (15).")
      .def_property(
          "prediction_neighbours",
          [](const Options& o) { return o.likelihood.vecchia.prediction_neighbours; },
          [](Options& o, int v) { o.likelihood.vecchia.prediction_neighbours = v; },
          "solver 'vecchia': training samples each prediction is kriged from (200).")
      .def_property(
          "full_scale_above", [](const Options& o) { return o.likelihood.full_scale_above; },
          [](Options& o, int v) { o.likelihood.full_scale_above = v; },
          "auto: SE and Matern kernels are dense up to this many samples (5000).")
      .def_property(
          "threads", [](const Options& o) { return o.likelihood.threads; },
          [](Options& o, int v) { o.likelihood.threads = v; }, "OpenMP threads (0 = default).")
      .def_property(
          "max_iterations", [](const Options& o) { return o.optimizer.max_iterations; },
          [](Options& o, int v) { o.optimizer.max_iterations = v; }, "PLM iterations.")
      .def_property(
          "noise_stages", [](const Options& o) { return o.binary.noise_stages; },
          [](Options& o, int v) { o.binary.noise_stages = v; },
          "Stages of the flip search's noise continuation (1 = none).");
}

}  // namespace

void DefineOptions(py::module_& m) {
  py::class_<Options> options(
      m, "Options",
      "LeveragedGP options. Options(**kwargs) sets any of the properties; with a "
      "regularizer other than l1 (or groups) and no method, the method is proximal.");
  options.def(py::init(&MakeOptions));
  AddFitProperties(options);
  AddRobustStartProperties(options);
  AddSolverProperties(options);
  options.def(
      "validate",
      [](const Options& o) {
        std::string error;
        if (!o.IsValid(&error)) throw py::value_error(error);
      },
      "Raises ValueError naming the first invalid field.");
}

}  // namespace python
}  // namespace levgp
