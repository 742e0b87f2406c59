#include "levgp/version.h"

namespace levgp {

const char* Version() { return LEVGP_VERSION_STRING; }

}  // namespace levgp
