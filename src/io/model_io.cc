#include "levgp/io/model_io.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

#include "levgp/io/dataset_io.h"
#include "levgp/linalg/rank_samples.h"
#include "levgp/linalg/rank_tasks.h"

namespace levgp {
namespace {

using Json = nlohmann::json;

std::vector<std::string> DefaultNames(const char* prefix, int count) {
  std::vector<std::string> names;
  for (int i = 0; i < count; ++i) names.push_back(prefix + std::to_string(i + 1));
  return names;
}

Json MatrixRows(const Eigen::MatrixXd& matrix) {
  Json rows = Json::array();
  for (Eigen::Index r = 0; r < matrix.rows(); ++r) {
    Json row = Json::array();
    for (Eigen::Index c = 0; c < matrix.cols(); ++c) row.push_back(matrix(r, c));
    rows.push_back(std::move(row));
  }
  return rows;
}

// Typed, path-named access to the parsed document: every failure says which field and why, and no
// nlohmann exception escapes LoadModel.
class Reader {
 public:
  Reader(std::string path, std::string* error) : path_(std::move(path)), error_(error) {}

  bool Fail(const std::string& message) {
    *error_ = path_ + ": " + message;
    return false;
  }

  const Json* Field(const Json& object, const std::string& key, const std::string& where) {
    const std::string name = where.empty() ? key : where + "." + key;
    if (!object.is_object()) {
      Fail("'" + (where.empty() ? std::string("(document)") : where) + "' is not an object");
      return nullptr;
    }
    const auto it = object.find(key);
    if (it == object.end()) {
      Fail("missing field '" + name + "'");
      return nullptr;
    }
    return &*it;
  }

  bool String(const Json& object, const std::string& key, const std::string& where,
              std::string* out) {
    const Json* field = Field(object, key, where);
    if (field == nullptr) return false;
    if (!field->is_string()) return Fail("field '" + Name(key, where) + "' is not a string");
    *out = field->get<std::string>();
    return true;
  }

  bool Integer(const Json& object, const std::string& key, const std::string& where, int* out) {
    const Json* field = Field(object, key, where);
    if (field == nullptr) return false;
    if (!field->is_number_integer()) {
      return Fail("field '" + Name(key, where) + "' is not an integer");
    }
    *out = field->get<int>();
    return true;
  }

  bool Number(const Json& value, const std::string& name, double* out) {
    if (!value.is_number()) return Fail("field '" + name + "' is not a number");
    *out = value.get<double>();
    if (!std::isfinite(*out)) return Fail("field '" + name + "' is not finite");
    return true;
  }

  bool Number(const Json& object, const std::string& key, const std::string& where, double* out) {
    const Json* field = Field(object, key, where);
    return field != nullptr && Number(*field, Name(key, where), out);
  }

  bool StringList(const Json& object, const std::string& key, const std::string& where,
                  std::vector<std::string>* out) {
    const Json* field = Field(object, key, where);
    if (field == nullptr) return false;
    if (!field->is_array()) return Fail("field '" + Name(key, where) + "' is not an array");
    out->clear();
    for (const Json& item : *field) {
      if (!item.is_string()) {
        return Fail("field '" + Name(key, where) + "' holds a non-string entry");
      }
      out->push_back(item.get<std::string>());
    }
    return true;
  }

  bool Vector(const Json& object, const std::string& key, const std::string& where,
              std::vector<double>* out) {
    const Json* field = Field(object, key, where);
    if (field == nullptr) return false;
    const std::string name = Name(key, where);
    if (!field->is_array()) return Fail("field '" + name + "' is not an array");
    out->clear();
    for (size_t i = 0; i < field->size(); ++i) {
      double value = 0.0;
      if (!Number((*field)[i], name + "[" + std::to_string(i) + "]", &value)) return false;
      out->push_back(value);
    }
    return true;
  }

  // An array of `rows` arrays of `cols` numbers.
  bool Matrix(const Json& object, const std::string& key, const std::string& where, int rows,
              int cols, Eigen::MatrixXd* out) {
    const Json* field = Field(object, key, where);
    if (field == nullptr) return false;
    const std::string name = Name(key, where);
    if (!field->is_array()) return Fail("field '" + name + "' is not an array");
    if (static_cast<int>(field->size()) != rows) {
      return Fail("field '" + name + "' has " + std::to_string(field->size()) + " rows, expected " +
                  std::to_string(rows));
    }
    out->resize(rows, cols);
    for (int r = 0; r < rows; ++r) {
      const Json& row = (*field)[r];
      const std::string row_name = name + "[" + std::to_string(r) + "]";
      if (!row.is_array()) return Fail("field '" + row_name + "' is not an array");
      if (static_cast<int>(row.size()) != cols) {
        return Fail("field '" + row_name + "' has " + std::to_string(row.size()) +
                    " entries, expected " + std::to_string(cols));
      }
      for (int c = 0; c < cols; ++c) {
        if (!Number(row[c], row_name + "[" + std::to_string(c) + "]", &(*out)(r, c))) return false;
      }
    }
    return true;
  }

 private:
  static std::string Name(const std::string& key, const std::string& where) {
    return where.empty() ? key : where + "." + key;
  }

  std::string path_;
  std::string* error_;
};

// The "kernel" object of a model or checkpoint file (ReadKernel reads it back). The stored
// values, not exp(log(.)), so that they survive bit for bit.
Json KernelJson(const Kernel& kernel) {
  Json hyper = Json::object();
  hyper["g2"] = kernel.signal_variance();
  if (kernel.type() == KernelType::kWendland) {
    hyper["radius"] = kernel.support_radius();
  } else {
    hyper["l2"] = kernel.length_scale2();
  }
  hyper["w2"] = kernel.noise_variance();
  return {{"type", ToString(kernel.type())},
          {"hyperparameters", hyper},
          {"smoothness", kernel.smoothness()},
          {"input_scales", kernel.input_scales()}};
}

// The "kernel" object of a model or checkpoint file: type, hyperparameters by short name,
// smoothness and ARD input scales.
bool ReadKernel(const Json& document, Reader* reader_pointer, Kernel* kernel) {
  Reader& reader = *reader_pointer;
  const Json* kernel_json = reader.Field(document, "kernel", "");
  if (kernel_json == nullptr) return false;
  std::string type_text;
  if (!reader.String(*kernel_json, "type", "kernel", &type_text)) return false;
  KernelType type;
  if (!FromString(type_text, &type)) {
    return reader.Fail("field 'kernel.type' is '" + type_text +
                       "', expected 'se', 'matern' or 'wendland'");
  }
  const Json* hyper = reader.Field(*kernel_json, "hyperparameters", "kernel");
  if (hyper == nullptr) return false;
  const std::string where = "kernel.hyperparameters";
  double signal_variance = 0.0, scale = 0.0, noise_variance = 0.0;
  if (!reader.Number(*hyper, "g2", where, &signal_variance) ||
      !reader.Number(*hyper, type == KernelType::kWendland ? "radius" : "l2", where, &scale) ||
      !reader.Number(*hyper, "w2", where, &noise_variance)) {
    return false;
  }
  int smoothness = 1;
  if (!reader.Integer(*kernel_json, "smoothness", "kernel", &smoothness)) return false;
  std::vector<double> input_scales;
  if (!reader.Vector(*kernel_json, "input_scales", "kernel", &input_scales)) return false;
  *kernel = Kernel::Of(type, signal_variance, scale, noise_variance, smoothness);
  kernel->set_input_scales(input_scales);
  return true;
}

bool ParseText(const std::string& text, const std::string& path, Json* document,
               std::string* error) {
  if (text.empty()) {
    *error = path + ": empty model file";
    return false;
  }
  try {
    *document = Json::parse(text);
  } catch (const Json::parse_error& e) {
    *error = path + ": corrupt or truncated JSON at byte " + std::to_string(e.byte) + " (of " +
             std::to_string(text.size()) + "): " + e.what();
    return false;
  } catch (const std::exception& e) {
    *error = path + ": cannot parse JSON: " + e.what();
    return false;
  }
  return true;
}

bool ParseDocument(const std::string& path, Json* document, std::string* error) {
  std::ifstream stream(path, std::ios::binary);
  if (!stream) {
    *error = path + ": cannot open model file: " + std::strerror(errno);
    return false;
  }
  std::ostringstream buffer;
  buffer << stream.rdbuf();
  return ParseText(buffer.str(), path, document, error);
}

// The model group of the options (modulation, centring, prior mean, output scales).
bool ReadModelOptions(const Json& document, Reader* reader, ModelOptions* model) {
  std::string modulation_text;
  if (!reader->String(document, "modulation", "", &modulation_text)) return false;
  if (!FromString(modulation_text, &model->modulation)) {
    return reader->Fail("field 'modulation' is '" + modulation_text +
                        "', expected 'smooth' or 'linear'");
  }
  // "center_outputs" is the key of the files written before 24 December 2026.
  const char* centre_key =
      document.contains("centre_outputs") || !document.contains("center_outputs")
          ? "centre_outputs"
          : "center_outputs";
  const Json* centre = reader->Field(document, centre_key, "");
  if (centre == nullptr) return false;
  if (!centre->is_boolean())
    return reader->Fail("field '" + std::string(centre_key) + "' is not a boolean");
  model->centre_outputs = centre->get<bool>();
  if (document.contains("mean")) {  // absent from models before the linear mean: constant
    std::string mean_text;
    if (!reader->String(document, "mean", "", &mean_text)) return false;
    if (!FromString(mean_text, &model->mean))
      return reader->Fail("field 'mean' is '" + mean_text + "', expected 'constant' or 'linear'");
  }
  // Absent from models before per-output scales (and from one-output models of the median
  // centre, where it does not matter): those shared one scale.
  model->output_scale = OutputScale::kShared;
  if (document.contains("output_scale")) {
    std::string scale_text;
    if (!reader->String(document, "output_scale", "", &scale_text)) return false;
    if (!FromString(scale_text, &model->output_scale)) {
      return reader->Fail("field 'output_scale' is '" + scale_text +
                          "', expected 'robust', 'standard' or 'shared'");
    }
  }
  return true;
}

bool LoadFromDocument(const std::string& path, const Json& document,
                      std::unique_ptr<LeveragedGP>* model, ModelMetadata* meta,
                      std::string* error) {
  Reader reader(path, error);
  if (!document.is_object())
    return reader.Fail("not a levgp model (the document is not an object)");

  std::string format;
  if (!reader.String(document, "format", "", &format)) return false;
  if (format != kModelFormat) {
    return reader.Fail("not a levgp model (format is '" + format + "', expected '" + kModelFormat +
                       "')");
  }
  int version = 0;
  if (!reader.Integer(document, "format_version", "", &version)) return false;
  if (version != kModelFormatVersion) {
    return reader.Fail("format version " + std::to_string(version) +
                       " is not supported (this levgp reads " +
                       std::to_string(kModelFormatVersion) + ")");
  }

  Kernel kernel = Kernel::SquaredExponential(1.0, 1.0, 0.0);
  if (!ReadKernel(document, &reader, &kernel)) return false;

  // Options that matter for prediction.
  LeveragedGP::Options options;
  if (!ReadModelOptions(document, &reader, &options.model)) return false;
  const Json* likelihood = reader.Field(document, "likelihood", "");
  if (likelihood == nullptr) return false;
  std::string solver_text;
  if (!reader.String(*likelihood, "solver", "likelihood", &solver_text)) return false;
  if (!FromString(solver_text, &options.likelihood.solver)) {
    return reader.Fail("field 'likelihood.solver' is '" + solver_text +
                       "', expected 'dense', 'cholmod', 'full-scale', 'vecchia' or 'auto'");
  }
  // The nearest-neighbour model's fields came later; older files take the defaults.
  if (likelihood->contains("vecchia_neighbours") &&
      (!reader.Integer(*likelihood, "vecchia_neighbours", "likelihood",
                       &options.likelihood.vecchia.neighbours) ||
       !reader.Integer(*likelihood, "prediction_neighbours", "likelihood",
                       &options.likelihood.vecchia.prediction_neighbours))) {
    return false;
  }
  if (!reader.Integer(*likelihood, "dense_below", "likelihood", &options.likelihood.dense_below) ||
      !reader.Number(*likelihood, "max_sparse_density", "likelihood",
                     &options.likelihood.max_sparse_density) ||
      !reader.Integer(*likelihood, "threads", "likelihood", &options.likelihood.threads)) {
    return false;
  }
  // The full-scale fields came with format 3's successors; older files take the defaults.
  if (likelihood->contains("full_scale_above")) {
    int seed = static_cast<int>(options.likelihood.full_scale.seed);
    if (!reader.Integer(*likelihood, "full_scale_above", "likelihood",
                        &options.likelihood.full_scale_above) ||
        !reader.Integer(*likelihood, "inducing_points", "likelihood",
                        &options.likelihood.full_scale.inducing_points) ||
        !reader.Number(*likelihood, "taper_neighbours", "likelihood",
                       &options.likelihood.full_scale.taper_neighbours) ||
        !reader.Integer(*likelihood, "full_scale_seed", "likelihood", &seed)) {
      return false;
    }
    options.likelihood.full_scale.seed = static_cast<std::uint64_t>(seed);
    std::string full_scale_error;
    if (!options.likelihood.full_scale.IsValid(&full_scale_error))
      return reader.Fail("field 'likelihood': " + full_scale_error);
  }

  // Column names and training data.
  ModelMetadata loaded_meta;
  if (!reader.StringList(document, "input_columns", "", &loaded_meta.input_columns) ||
      !reader.StringList(document, "output_columns", "", &loaded_meta.output_columns)) {
    return false;
  }
  const auto description = document.find("description");
  if (description != document.end() && description->is_string()) {
    loaded_meta.description = description->get<std::string>();
  }
  const int d = static_cast<int>(loaded_meta.input_columns.size());
  const int m = static_cast<int>(loaded_meta.output_columns.size());
  if (d == 0) return reader.Fail("field 'input_columns' is empty");
  if (m == 0) return reader.Fail("field 'output_columns' is empty");
  const std::vector<double>& input_scales = kernel.input_scales();
  if (!input_scales.empty() && static_cast<int>(input_scales.size()) != d) {
    return reader.Fail("field 'kernel.input_scales' has " + std::to_string(input_scales.size()) +
                       " entries, expected " + std::to_string(d) + " (one per input column)");
  }
  std::string kernel_error;
  if (!kernel.IsValid(d, &kernel_error)) return reader.Fail("invalid kernel: " + kernel_error);

  const Json* training = reader.Field(document, "training", "");
  if (training == nullptr) return false;
  int n = 0;
  if (!reader.Integer(*training, "n", "training", &n)) return false;
  if (n <= 0) return reader.Fail("field 'training.n' is " + std::to_string(n) + ", expected > 0");
  Eigen::MatrixXd inputs, outputs;
  if (!reader.Matrix(*training, "inputs", "training", n, d, &inputs) ||
      !reader.Matrix(*training, "outputs", "training", n, m, &outputs)) {
    return false;
  }
  std::vector<double> leverage_values;
  if (!reader.Vector(*training, "leverage", "training", &leverage_values)) return false;
  if (static_cast<int>(leverage_values.size()) != n) {
    return reader.Fail("field 'training.leverage' has " + std::to_string(leverage_values.size()) +
                       " entries, expected " + std::to_string(n) + " (one per training row)");
  }
  const Eigen::VectorXd leverage = Eigen::Map<const Eigen::VectorXd>(leverage_values.data(), n);

  std::string options_error;
  if (!options.IsValid(&options_error)) return reader.Fail("invalid options: " + options_error);

  auto loaded = std::make_unique<LeveragedGP>(kernel, options);
  std::string condition_error;
  if (!loaded->Condition(inputs, outputs, leverage, &condition_error)) {
    return reader.Fail("cannot condition the model on its training data: " + condition_error);
  }
  *model = std::move(loaded);
  if (meta != nullptr) *meta = std::move(loaded_meta);
  return true;
}

}  // namespace

namespace {

// Everything of the model file but the training data, whose inputs and outputs `training` gives
// (the whole rows here, or placeholders that SaveModelFromRanks replaces). *error on failure.
bool ModelDocument(const LeveragedGP& model, const ModelMetadata& meta, const std::string& path,
                   int n, int d, int m, Json inputs, Json outputs, Json* document,
                   std::string* error) {
  if (!model.is_conditioned()) {
    *error = path + ": cannot save a model that was neither fitted nor conditioned";
    return false;
  }
  const std::vector<std::string> input_columns =
      meta.input_columns.empty() ? DefaultNames("x", d) : meta.input_columns;
  const std::vector<std::string> output_columns =
      meta.output_columns.empty() ? DefaultNames("y", m) : meta.output_columns;
  if (static_cast<int>(input_columns.size()) != d) {
    *error = path + ": " + std::to_string(input_columns.size()) + " input column names for " +
             std::to_string(d) + " input dimensions";
    return false;
  }
  if (static_cast<int>(output_columns.size()) != m) {
    *error = path + ": " + std::to_string(output_columns.size()) + " output column names for " +
             std::to_string(m) + " outputs";
    return false;
  }
  if (model.leverage().size() != n) {
    *error = path + ": the model's leverages, inputs and outputs disagree in length";
    return false;
  }
  const Kernel& kernel = model.kernel();
  *document = Json::object();
  (*document)["format"] = kModelFormat;
  (*document)["format_version"] = kModelFormatVersion;
  (*document)["kernel"] = KernelJson(kernel);
  (*document)["kernel"]["hyperparameter_names"] = kernel.HyperparameterNames();
  const LeveragedGP::Options& options = model.options();
  (*document)["modulation"] = ToString(options.model.modulation);
  (*document)["centre_outputs"] = options.model.centre_outputs;
  // Only when not the default, so that the files of constant-mean models stay as they were.
  if (options.model.mean != MeanFunction::kConstant)
    (*document)["mean"] = ToString(options.model.mean);
  // The rule the loaded model recomputes its centres and scales by (a model fitted on the ranks
  // shared one scale and took the median), wherever it changes them: with several outputs, and
  // with kStandard's mean for one; and the scales themselves for readers of the file.
  const OutputScale scale_rule =
      model.rank_samples().handle != 0 ? OutputScale::kShared : options.model.output_scale;
  if (model.output_scale().size() > 1 || scale_rule == OutputScale::kStandard) {
    (*document)["output_scale"] = ToString(scale_rule);
    (*document)["output_scales"] = std::vector<double>(
        model.output_scale().data(), model.output_scale().data() + model.output_scale().size());
  }
  // A model fitted on the ranks is loaded in one process: it names the solver it needs there.
  const SolverType solver =
      model.rank_samples().handle != 0 ? SolverType::kAuto : options.likelihood.solver;
  (*document)["likelihood"] = {
      {"solver", ToString(solver)},
      {"dense_below", options.likelihood.dense_below},
      {"max_sparse_density", options.likelihood.max_sparse_density},
      {"threads", options.likelihood.threads},
      {"full_scale_above", options.likelihood.full_scale_above},
      {"inducing_points", options.likelihood.full_scale.inducing_points},
      {"taper_neighbours", options.likelihood.full_scale.taper_neighbours},
      {"full_scale_seed", static_cast<int>(options.likelihood.full_scale.seed)},
      {"vecchia_neighbours", options.likelihood.vecchia.neighbours},
      {"prediction_neighbours", options.likelihood.vecchia.prediction_neighbours}};
  (*document)["input_columns"] = input_columns;
  (*document)["output_columns"] = output_columns;
  Json leverage = Json::array();
  for (Eigen::Index i = 0; i < model.leverage().size(); ++i)
    leverage.push_back(model.leverage()[i]);
  (*document)["training"] = {{"n", n},
                             {"inputs", std::move(inputs)},
                             {"outputs", std::move(outputs)},
                             {"leverage", leverage}};
  if (!meta.description.empty()) (*document)["description"] = meta.description;
  return true;
}

}  // namespace

bool SaveModel(const LeveragedGP& model, const ModelMetadata& meta, const std::string& path,
               std::string* error) {
  if (model.rank_samples().handle != 0) {
    *error = path + ": the model's training samples live on the MPI ranks (SaveModelFromRanks)";
    return false;
  }
  const int d = static_cast<int>(model.inputs().cols());
  const int m = static_cast<int>(model.outputs().cols());
  const int n = static_cast<int>(model.inputs().rows());
  if (model.is_conditioned() && model.outputs().rows() != n) {
    *error = path + ": the model's leverages, inputs and outputs disagree in length";
    return false;
  }
  std::string content;
  try {
    Json document;
    if (!ModelDocument(model, meta, path, n, d, m, MatrixRows(model.inputs()),
                       MatrixRows(model.outputs()), &document, error))
      return false;
    // nlohmann writes doubles in the shortest form that reads back to the same bits.
    content = document.dump(1) + "\n";
  } catch (const std::exception& e) {
    *error = path + ": cannot encode the model as JSON: " + e.what();
    return false;
  }
  return WriteFileAtomically(path, content, error);
}

namespace {

constexpr char kInputsHere[] = "@levgp-inputs-from-the-ranks@";
constexpr char kOutputsHere[] = "@levgp-outputs-from-the-ranks@";

// This rank's rows of the block's inputs (outputs: values) as JSON arrays joined by commas.
std::string BlockRows(long long handle, bool outputs) {
  const RankBlock* block = FindRankBlock(static_cast<int>(handle));
  if (block == nullptr) return std::string();
  const int width = outputs ? block->outputs : block->dims;
  const std::vector<double>& values = outputs ? block->values : block->inputs;
  std::string text;
  for (int r = 0; r < block->rows(); ++r) {
    Json row = Json::array();
    for (int c = 0; c < width; ++c) row.push_back(values[static_cast<size_t>(r) * width + c]);
    if (r > 0) text.push_back(',');
    text += row.dump();
  }
  return text;
}

// Every rank's rows in rank order (file order) through *file on rank 0, one rank's text at a
// time; false on rank 0 when a write failed (the texts are still all received).
bool WriteRows(long long handle, bool outputs, AtomicFileWriter* file, std::string* error) {
  bool ok = file != nullptr, first = true;
  SendTextsToRoot(BlockRows(handle, outputs), [&](const std::string& text) {
    if (!ok || text.empty()) return;
    ok = file->Write(first ? text : "," + text, error);
    first = false;
  });
  return ok;
}

void SaveRowsTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  WriteRows(handle, false, nullptr, nullptr);
  WriteRows(handle, true, nullptr, nullptr);
}

constexpr int kSaveRowsTask = 6;
[[maybe_unused]] const bool kSaveRegistered =
    (RegisterRankTask(kSaveRowsTask, &SaveRowsTask), true);

}  // namespace

bool SaveModelFromRanks(const LeveragedGP& model, const ModelMetadata& meta,
                        const std::string& path, std::string* error) {
  const RankSamples& samples = model.rank_samples();
  if (samples.handle == 0) {
    *error = path + ": the model was not fitted on samples on the ranks (SaveModel)";
    return false;
  }
  std::string head;
  try {
    Json document;
    if (!ModelDocument(model, meta, path, static_cast<int>(samples.n), samples.dims,
                       samples.outputs, kInputsHere, kOutputsHere, &document, error))
      return false;
    head = document.dump(1) + "\n";
  } catch (const std::exception& e) {
    *error = path + ": cannot encode the model as JSON: " + e.what();
    return false;
  }
  const std::string inputs_mark = std::string("\"") + kInputsHere + "\"";
  const std::string outputs_mark = std::string("\"") + kOutputsHere + "\"";
  const size_t at_inputs = head.find(inputs_mark), at_outputs = head.find(outputs_mark);
  // The ranks send their rows whatever happens here, so that none waits for a rank 0 that left.
  AtomicFileWriter file;
  std::string open_error;
  const bool opened = file.Open(path, &open_error);
  StartRankTask(kSaveRowsTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  // The marks in document order: "inputs" sorts before "outputs".
  bool ok = opened && at_inputs < at_outputs && at_outputs != std::string::npos;
  if (ok) ok = file.Write(head.substr(0, at_inputs) + "[", error);
  ok = WriteRows(handle, false, ok ? &file : nullptr, error) && ok;
  if (ok) {
    const size_t after_inputs = at_inputs + inputs_mark.size();
    ok = file.Write("]" + head.substr(after_inputs, at_outputs - after_inputs) + "[", error);
  }
  ok = WriteRows(handle, true, ok ? &file : nullptr, error) && ok;
  if (ok) ok = file.Write("]" + head.substr(at_outputs + outputs_mark.size()), error);
  if (!opened) *error = open_error;
  if (!ok) {
    file.Abort();
    return false;
  }
  return file.Commit(error);
}

bool LoadModel(const std::string& path, std::unique_ptr<LeveragedGP>* model, ModelMetadata* meta,
               std::string* error) {
  Json document;
  if (!ParseDocument(path, &document, error)) return false;
  try {
    return LoadFromDocument(path, document, model, meta, error);
  } catch (const std::exception& e) {
    *error = path + ": malformed model file: " + e.what();
    return false;
  }
}

bool ParseModel(const std::string& text, const std::string& path,
                std::unique_ptr<LeveragedGP>* model, ModelMetadata* meta, std::string* error) {
  Json document;
  if (!ParseText(text, path, &document, error)) return false;
  try {
    return LoadFromDocument(path, document, model, meta, error);
  } catch (const std::exception& e) {
    *error = path + ": malformed model file: " + e.what();
    return false;
  }
}

namespace {

// FNV-1a: the fingerprint's hash, continued over `size` more bytes.
std::uint64_t Mix(std::uint64_t hash, const void* data, size_t size) {
  const unsigned char* bytes = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < size; ++i) {
    hash ^= bytes[i];
    hash *= 1099511628211ULL;
  }
  return hash;
}

constexpr std::uint64_t kFingerprintStart = 1469598103934665603ULL;

std::uint64_t ShapeHash(long long n, long long d, long long m) {
  const long long shape[4] = {n, d, n, m};
  return Mix(kFingerprintStart, shape, sizeof(shape));
}

// Continues the hash over the samples on the ranks, column after column as the matrices store
// them, each column through the ranks in file order.
std::uint64_t MixRankColumns(long long handle, std::uint64_t hash) {
  const RankBlock* block = FindRankBlock(static_cast<int>(handle));
  for (int outputs = 0; outputs < 2; ++outputs) {
    const int width = outputs ? block->outputs : block->dims;
    const std::vector<double>& values = outputs ? block->values : block->inputs;
    for (int c = 0; c < width; ++c) {
      hash = ChainOverRanks(hash, [&](std::uint64_t state) {
        for (int r = 0; r < block->rows(); ++r)
          state = Mix(state, &values[static_cast<size_t>(r) * width + c], sizeof(double));
        return state;
      });
    }
  }
  return hash;
}

void FingerprintTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  MixRankColumns(handle, 0);
}

constexpr int kFingerprintTask = 7;
[[maybe_unused]] const bool kFingerprintRegistered =
    (RegisterRankTask(kFingerprintTask, &FingerprintTask), true);

}  // namespace

std::uint64_t DataFingerprint(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs) {
  // FNV-1a over the shapes and the bytes of every double: any changed value changes it.
  const long long shape[4] = {
      static_cast<long long>(inputs.rows()), static_cast<long long>(inputs.cols()),
      static_cast<long long>(outputs.rows()), static_cast<long long>(outputs.cols())};
  std::uint64_t hash = Mix(kFingerprintStart, shape, sizeof(shape));
  hash = Mix(hash, inputs.data(), sizeof(double) * static_cast<size_t>(inputs.size()));
  return Mix(hash, outputs.data(), sizeof(double) * static_cast<size_t>(outputs.size()));
}

std::uint64_t DataFingerprint(const RankSamples& samples) {
  StartRankTask(kFingerprintTask);
  long long handle = samples.handle;
  BroadcastValue(&handle);
  return MixRankColumns(handle, ShapeHash(samples.n, samples.dims, samples.outputs));
}

bool SaveCheckpoint(const Checkpoint& checkpoint, const std::string& path, std::string* error) {
  std::string content;
  try {
    Json leverage = Json::array();
    for (Eigen::Index i = 0; i < checkpoint.leverage.size(); ++i)
      leverage.push_back(checkpoint.leverage[i]);
    Json document = Json::object();
    document["format"] = kCheckpointFormat;
    document["format_version"] = kCheckpointFormatVersion;
    // A string: JSON numbers are doubles for many readers, which would round a 64-bit hash.
    document["data_fingerprint"] = std::to_string(checkpoint.data_fingerprint);
    document["stage"] = checkpoint.stage;
    document["search_stage"] = checkpoint.search_stage;
    document["kernel"] = KernelJson(checkpoint.kernel);
    document["n"] = static_cast<long long>(checkpoint.leverage.size());
    document["leverage"] = leverage;
    content = document.dump(1) + "\n";
  } catch (const std::exception& e) {
    *error = path + ": cannot encode the checkpoint as JSON: " + e.what();
    return false;
  }
  return WriteFileAtomically(path, content, error);
}

namespace {

bool CheckpointFromDocument(const std::string& path, const Json& document, Checkpoint* checkpoint,
                            std::string* error) {
  Reader reader(path, error);
  if (!document.is_object()) return reader.Fail("not a levgp checkpoint (not a JSON object)");
  std::string format;
  if (!reader.String(document, "format", "", &format)) return false;
  if (format != kCheckpointFormat) {
    return reader.Fail("not a levgp checkpoint (format is '" + format + "', expected '" +
                       kCheckpointFormat + "')");
  }
  int version = 0;
  if (!reader.Integer(document, "format_version", "", &version)) return false;
  if (version != kCheckpointFormatVersion) {
    return reader.Fail("checkpoint format version " + std::to_string(version) +
                       " is not supported (this levgp reads " +
                       std::to_string(kCheckpointFormatVersion) + ")");
  }
  std::string fingerprint;
  if (!reader.String(document, "data_fingerprint", "", &fingerprint)) return false;
  errno = 0;
  char* end = nullptr;
  const unsigned long long value = std::strtoull(fingerprint.c_str(), &end, 10);
  if (fingerprint.empty() || *end != '\0' || errno != 0 || fingerprint[0] == '-') {
    return reader.Fail("field 'data_fingerprint' is not an unsigned decimal integer");
  }
  int stage = 0;
  if (!reader.Integer(document, "stage", "", &stage)) return false;
  int search_stage = -1;  // optional: older checkpoints resume at the first noise stage
  if (document.contains("search_stage") &&
      !reader.Integer(document, "search_stage", "", &search_stage)) {
    return false;
  }
  if (search_stage < -1) return reader.Fail("field 'search_stage' is below -1");
  Kernel kernel = Kernel::SquaredExponential(1.0, 1.0, 0.0);
  if (!ReadKernel(document, &reader, &kernel)) return false;
  std::string kernel_error;
  if (!kernel.IsValid(0, &kernel_error)) return reader.Fail("invalid kernel: " + kernel_error);
  int n = 0;
  if (!reader.Integer(document, "n", "", &n)) return false;
  if (n <= 0) return reader.Fail("field 'n' is " + std::to_string(n) + ", expected > 0");
  std::vector<double> leverage;
  if (!reader.Vector(document, "leverage", "", &leverage)) return false;
  if (static_cast<int>(leverage.size()) != n) {
    return reader.Fail("field 'leverage' has " + std::to_string(leverage.size()) +
                       " entries, expected " + std::to_string(n));
  }
  for (size_t i = 0; i < leverage.size(); ++i) {
    if (!(leverage[i] >= -1.0 && leverage[i] <= 1.0)) {
      return reader.Fail("field 'leverage[" + std::to_string(i) + "]' is outside [-1, 1]");
    }
  }
  checkpoint->kernel = kernel;
  checkpoint->leverage = Eigen::Map<const Eigen::VectorXd>(leverage.data(), n);
  checkpoint->data_fingerprint = value;
  checkpoint->stage = stage;
  checkpoint->search_stage = search_stage;
  return true;
}

}  // namespace

bool LoadCheckpoint(const std::string& path, Checkpoint* checkpoint, std::string* error) {
  Json document;
  if (!ParseDocument(path, &document, error)) return false;
  try {
    return CheckpointFromDocument(path, document, checkpoint, error);
  } catch (const std::exception& e) {
    *error = path + ": malformed checkpoint: " + e.what();
    return false;
  }
}

}  // namespace levgp
