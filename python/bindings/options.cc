#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <type_traits>
#include <utility>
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

// A property of the setting that `access` reaches inside Options' groups.
template <typename Access>
void Setting(py::class_<Options>& options, const char* name, Access access, const char* doc = "") {
  using T = std::decay_t<decltype(access(std::declval<Options&>()))>;
  options.def_property(
      name, [access](Options& o) { return access(o); },
      [access](Options& o, const T& value) { access(o) = value; }, doc);
}

// An enum setting as Python's strings: the library's ToString out, `parse` in.
template <typename Access, typename Parse>
void EnumSetting(py::class_<Options>& options, const char* name, Access access, Parse parse,
                 const char* doc) {
  options.def_property(
      name, [access](Options& o) { return std::string(ToString(access(o))); },
      [access, parse](Options& o, const std::string& text) { access(o) = parse(text); }, doc);
}

// Options' properties by what they tune. DefineOptions adds the groups in this order, which is
// the order Options.__dict__ keeps.
void AddFitProperties(py::class_<Options>& options) {
  EnumSetting(
      options, "modulation", [](Options & o) -> auto& { return o.model.modulation; },
      ParseModulation, "'smooth' (Eq. 2, default) or 'linear' (Eq. 1).");
  EnumSetting(
      options, "method", [](Options & o) -> auto& { return o.search.method; }, ParseMethod,
      "'binary' (flip search, default), 'proximal' (the paper's PLM, Eq. 11) or 'none' (the "
      "plain GP: leverages fixed at 1, hyperparameters by maximum likelihood on all samples).");
  EnumSetting(
      options, "regularizer", [](Options & o) -> auto& { return o.search.penalty.regularizer; },
      ParseRegularizer, "'l1' (the paper's), 'l2' or 'none' (proximal method).");
  Setting(
      options, "lambda_", [](Options & o) -> auto& { return o.search.penalty.lambda; },
      "Regulariser weight (a log-likelihood gain per flagged sample), one for every method (2).");
  EnumSetting(
      options, "start", [](Options & o) -> auto& { return o.search.start; }, ParseStart,
      "'residual' (default), 'jitter' or 'given' (fit's initial_leverage).");
  Setting(
      options, "start_threshold", [](Options & o) -> auto& { return o.search.start_threshold; });
  Setting(
      options, "start_jitter", [](Options & o) -> auto& { return o.search.start_jitter; });
  Setting(
      options, "seed", [](Options & o) -> auto& { return o.seed; });
  Setting(
      options, "centre_outputs", [](Options & o) -> auto& { return o.model.centre_outputs; },
      "Subtract each output's median before fitting (default True).");
  Setting(
      options, "center_outputs", [](Options & o) -> auto& { return o.model.centre_outputs; },
      "Deprecated spelling of centre_outputs (until the release after 24 December 2026).");
  EnumSetting(
      options, "mean", [](Options & o) -> auto& { return o.model.mean; },
      [](const std::string& t) { return ParseEnum<MeanFunction>(t, "mean", "constant or linear"); },
      "'constant' (each output's median, default) or 'linear' (a plane in the inputs by least "
      "absolute deviations; the GP models what it leaves).");
  EnumSetting(
      options, "output_scale", [](Options & o) -> auto& { return o.model.output_scale; },
      [](const std::string& t) {
        return ParseEnum<OutputScale>(t, "output_scale", "robust, standard or shared");
      },
      "With several outputs: 'robust' (default; each output its own scale, 1.4826 MAD), "
      "'standard' (mean and standard deviation, scikit-learn's normalize_y) or 'shared'.");
  Setting(
      options, "fit_hyperparameters", [](Options & o) -> auto& { return o.hyperparameters.fit; });
  Setting(
      options, "max_alternations",
      [](Options & o) -> auto& { return o.hyperparameters.max_alternations; });
  Setting(
      options, "alternation_tolerance",
      [](Options & o) -> auto& { return o.hyperparameters.alternation_tolerance; });
}

void AddRobustStartProperties(py::class_<Options>& options) {
  Setting(
      options, "robust_start", [](Options & o) -> auto& { return o.hyperparameters.robust_start; },
      "Fitted hyperparameters from RobustStart (trimmed maximum likelihood; default) instead of "
      "maximum likelihood on all samples.");
  Setting(
      options, "robust_search", [](Options & o) -> auto& { return o.search.refine_robust_start; },
      "Refine the robust start's flags by the binary flip search.");
  Setting(
      options, "flag_threshold", [](Options & o) -> auto& { return o.robust_start.flag_threshold; },
      "Robust standard deviations beyond which the robust start flags a sample (4.81: a "
      "Student-t clean law of 8 degrees of freedom at a false-alarm rate of 1e-3).");
  Setting(
      options, "final_refit", [](Options & o) -> auto& { return o.robust_start.final_refit; },
      "Refit the kernel on the final inliers alone and recompute the flags (default True).");
  Setting(
      options, "block_neighbours",
      [](Options & o) -> auto& { return o.robust_start.block_neighbours; },
      "Nearest inliers left out with each sample for its block residual (20; 0: off).");
  options.def_property(
      "kernel_candidates",
      [](const Options& o) {
        std::vector<std::string> names;
        for (const Kernel& k : o.robust_start.kernel_candidates) names.push_back(k.Name());
        return names;
      },
      [](Options& o, const std::vector<std::string>& names) {
        o.robust_start.kernel_candidates.clear();
        for (const std::string& name : names) {
          KernelType type;
          int smoothness;
          ParseKernelName(name, &type, &smoothness);
          o.robust_start.kernel_candidates.push_back(Kernel::Of(type, 1.0, 1.0, 1.0, smoothness));
        }
      },
      "Kernels (names) the robust start compares with its own on its inliers, keeping the "
      "likeliest; `levgp fit --kernel auto` uses matern12, matern32, matern52.");
  Setting(
      options, "fixed", [](Options & o) -> auto& { return o.hyperparameters.fit_options.fixed; },
      "Hyperparameters (short names) held fixed when fit_hyperparameters.");
}

void AddSolverProperties(py::class_<Options>& options) {
  EnumSetting(
      options, "solver", [](Options & o) -> auto& { return o.likelihood.solver; }, ParseSolver,
      "'auto' (default: se, matern dense up to full_scale_above samples, beyond it vecchia, or "
      "full-scale with groups), 'dense', 'cholmod', 'full-scale' or 'vecchia' (nearest "
      "neighbours).");
  Setting(
      options, "inducing_points",
      [](Options & o) -> auto& { return o.likelihood.full_scale.inducing_points; },
      "Full-scale approximation: inducing points of the low rank (400).");
  Setting(
      options, "taper_neighbours",
      [](Options & o) -> auto& { return o.likelihood.full_scale.taper_neighbours; },
      "Full-scale approximation: mean neighbours inside the taper (50).");
  Setting(
      options, "neighbours", [](Options & o) -> auto& { return o.likelihood.vecchia.neighbours; },
      "solver 'vecchia': earlier samples each sample is conditioned on (15).");
  Setting(
      options, "prediction_neighbours",
      [](Options & o) -> auto& { return o.likelihood.vecchia.prediction_neighbours; },
      "solver 'vecchia': training samples each prediction is kriged from (200).");
  Setting(
      options, "full_scale_above",
      [](Options & o) -> auto& { return o.likelihood.full_scale_above; },
      "auto: SE and Matern kernels are dense up to this many samples (5000).");
  Setting(
      options, "threads", [](Options & o) -> auto& { return o.likelihood.threads; },
      "OpenMP threads (0 = default).");
  Setting(
      options, "max_iterations",
      [](Options & o) -> auto& { return o.search.proximal.max_iterations; }, "PLM iterations.");
  Setting(
      options, "noise_stages", [](Options & o) -> auto& { return o.search.flip.noise_stages; },
      "Stages of the flip search's noise continuation (1 = none).");
}

}  // namespace

void DefineOptions(py::module_& m) {
  py::class_<Options> options(
      m, "Options",
      "LeveragedGP options. Options(**kwargs) sets any of the properties; with a "
      "regularizer other than l1 and no method, the method is proximal. Groups of tied samples "
      "are an argument of LeveragedGP.fit.");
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
