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
void DefineSummaries(py::module_& m) {
  using Summary = LeveragedGP::Summary;
  py::class_<LeverageOptimizer::Summary>(m, "ProximalSummary")
      .def_property_readonly(
          "termination",
          [](const LeverageOptimizer::Summary& s) { return std::string(ToString(s.termination)); })
      .def_readonly("message", &LeverageOptimizer::Summary::message)
      .def_readonly("iterations", &LeverageOptimizer::Summary::iterations)
      .def_readonly("evaluations", &LeverageOptimizer::Summary::evaluations)
      .def_readonly("initial_objective", &LeverageOptimizer::Summary::initial_objective)
      .def_readonly("final_objective", &LeverageOptimizer::Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood",
                    &LeverageOptimizer::Summary::final_log_marginal_likelihood)
      .def_readonly("sparsity", &LeverageOptimizer::Summary::sparsity)
      .def_readonly("seconds", &LeverageOptimizer::Summary::seconds)
      .def_property_readonly("objective_trace",
                             [](const LeverageOptimizer::Summary& s) {
                               std::vector<double> t;
                               for (const auto& r : s.trace) t.push_back(r.objective);
                               return t;
                             })
      .def("brief_report", &LeverageOptimizer::Summary::BriefReport)
      .def("full_report", &LeverageOptimizer::Summary::FullReport)
      .def("__repr__", &LeverageOptimizer::Summary::BriefReport);
  py::class_<BinaryLeverageSearch::Summary>(m, "BinarySummary")
      .def_readonly("success", &BinaryLeverageSearch::Summary::success)
      .def_readonly("message", &BinaryLeverageSearch::Summary::message)
      .def_readonly("rounds", &BinaryLeverageSearch::Summary::rounds)
      .def_readonly("flips", &BinaryLeverageSearch::Summary::flips)
      .def_readonly("rejected_batches", &BinaryLeverageSearch::Summary::rejected_batches)
      .def_readonly("initial_objective", &BinaryLeverageSearch::Summary::initial_objective)
      .def_readonly("final_objective", &BinaryLeverageSearch::Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood",
                    &BinaryLeverageSearch::Summary::final_log_marginal_likelihood)
      .def_readonly("flagged", &BinaryLeverageSearch::Summary::flagged)
      .def_readonly("seconds", &BinaryLeverageSearch::Summary::seconds)
      .def_readonly("objective_trace", &BinaryLeverageSearch::Summary::objective_trace)
      .def("brief_report", &BinaryLeverageSearch::Summary::BriefReport)
      .def("__repr__", &BinaryLeverageSearch::Summary::BriefReport);
  py::class_<HyperparameterFit::Summary>(m, "HyperparameterSummary")
      .def_readonly("converged", &HyperparameterFit::Summary::converged)
      .def_readonly("message", &HyperparameterFit::Summary::message)
      .def_readonly("iterations", &HyperparameterFit::Summary::iterations)
      .def_readonly("initial_log_marginal_likelihood",
                    &HyperparameterFit::Summary::initial_log_marginal_likelihood)
      .def_readonly("final_log_marginal_likelihood",
                    &HyperparameterFit::Summary::final_log_marginal_likelihood)
      .def_readonly("seconds", &HyperparameterFit::Summary::seconds)
      .def("brief_report", &HyperparameterFit::Summary::BriefReport)
      .def("__repr__", &HyperparameterFit::Summary::BriefReport);
  py::class_<RobustStart::Summary>(m, "RobustStartSummary")
      .def_readonly("success", &RobustStart::Summary::success)
      .def_readonly("message", &RobustStart::Summary::message)
      .def_readonly("steps", &RobustStart::Summary::steps)
      .def_readonly("samples", &RobustStart::Summary::samples)
      .def_readonly("flagged", &RobustStart::Summary::flagged)
      .def_readonly("noise_correction", &RobustStart::Summary::noise_correction)
      .def_readonly("on_every_sample", &RobustStart::Summary::on_every_sample)
      .def_readonly("final_refits", &RobustStart::Summary::final_refits,
                    "refits on the final inliers (Options.robust.final_refit)")
      .def_readonly("final_changed", &RobustStart::Summary::final_changed)
      .def_readonly("flag_rule", &RobustStart::Summary::flag_rule,
                    "the flags' threshold and the clean law it assumes")
      .def_readonly("scores", &RobustStart::Summary::scores,
                    "per sample: residual from the final inliers in robust standard deviations")
      .def_readonly("trimmed_per_step", &RobustStart::Summary::trimmed_per_step)
      .def_readonly("fits", &RobustStart::Summary::fits)
      .def_readonly("seconds", &RobustStart::Summary::seconds)
      .def("brief_report", &RobustStart::Summary::BriefReport)
      .def("__repr__", &RobustStart::Summary::BriefReport);
  py::class_<Summary>(m, "Summary", "What LeveragedGP.fit did.")
      .def_readonly("success", &Summary::success)
      .def_readonly("message", &Summary::message)
      .def_readonly("solver", &Summary::solver)
      .def_property_readonly("start",
                             [](const Summary& s) { return std::string(ToString(s.start)); })
      .def_readonly("alternations", &Summary::alternations)
      .def_readonly("seconds", &Summary::seconds)
      .def_readonly("final_objective", &Summary::final_objective)
      .def_readonly("final_log_marginal_likelihood", &Summary::final_log_marginal_likelihood)
      .def_readonly("sparsity", &Summary::sparsity)
      .def_readonly("jitter", &Summary::jitter)
      .def_readonly("proximal", &Summary::optimizer)
      .def_readonly("binary", &Summary::binary)
      .def_readonly("hyperparameters", &Summary::hyperparameters)
      .def_readonly("robust", &Summary::robust)
      .def("brief_report", &Summary::BriefReport)
      .def("full_report", &Summary::FullReport)
      .def("__repr__", &Summary::BriefReport);
}

}  // namespace python
}  // namespace levgp
