#include "levgp/model/fit_options.h"

#include "kernels/enum_names.h"

namespace levgp {

namespace {
constexpr internal::EnumName<MeanFunction> kMeanFunctionNames[] = {
    {MeanFunction::kConstant, "constant"},
    {MeanFunction::kLinear, "linear"},
};
}  // namespace

const char* ToString(MeanFunction mean) { return internal::NameOf(kMeanFunctionNames, mean); }

bool FromString(const std::string& text, MeanFunction* mean) {
  return internal::ValueOf(kMeanFunctionNames, text, mean);
}

namespace {
constexpr internal::EnumName<OutputScale> kOutputScaleNames[] = {
    {OutputScale::kRobust, "robust"},
    {OutputScale::kStandard, "standard"},
    {OutputScale::kShared, "shared"},
};
}  // namespace

const char* ToString(OutputScale scale) { return internal::NameOf(kOutputScaleNames, scale); }

bool FromString(const std::string& text, OutputScale* scale) {
  return internal::ValueOf(kOutputScaleNames, text, scale);
}

namespace {

// The nested components' own fields that the fit sets from one place (the top, hyperparameters,
// resume): a value set there would be overwritten, so it is refused, naming where it belongs.
const char* MisplacedSetting(const FitOptions& o) {
  if (o.search.flip.should_stop || o.search.proximal.should_stop ||
      o.hyperparameters.fit_options.should_stop)
    return "a nested should_stop (set should_stop)";
  if (o.search.flip.on_round || o.search.proximal.on_iterate || o.search.flip.progress ||
      o.search.proximal.progress)
    return "a nested progress or checkpoint callback (set callback)";
  if (o.likelihood.vecchia.threads != 0)
    return "likelihood.vecchia.threads (set likelihood.threads)";
  return nullptr;
}

}  // namespace

bool FitOptions::IsValid(std::string* error) const {
  if (const char* misplaced = MisplacedSetting(*this)) {
    if (error) *error = std::string(misplaced) + ": the fit sets it from one place";
    return false;
  }
  return likelihood.IsValid(error) && StrategyOptions().IsValid(error);
}

RobustFit::Options FitOptions::StrategyOptions() const {
  RobustFit::Options options;
  options.search = search;
  options.robust_start = robust_start;
  options.hyperparameters = hyperparameters;
  options.resume = resume;
  return options;
}

FitControl FitOptions::Control() const {
  FitControl control;
  control.seed = seed;
  control.should_stop = should_stop;
  control.callback = callback;
  return control;
}

}  // namespace levgp
