// One table of names per enum, read both ways: the library's ToString and FromString pairs were
// the same switch and if-chain written for every enum. In kernels/, the lowest layer, so that
// every layer's enums can use it.
#ifndef LEVGP_SRC_KERNELS_ENUM_NAMES_H_
#define LEVGP_SRC_KERNELS_ENUM_NAMES_H_

#include <cstddef>
#include <string>

namespace levgp {
namespace internal {

template <typename Enum>
struct EnumName {
  Enum value;
  const char* name;
};

/// The first name of `value` in the table (its canonical spelling; later rows may be aliases),
/// or the first row's name for a value the table lacks.
template <typename Enum, std::size_t N>
const char* NameOf(const EnumName<Enum> (&names)[N], Enum value) {
  for (const EnumName<Enum>& entry : names)
    if (entry.value == value) return entry.name;
  return names[0].name;
}

/// The value named `text` (any of its spellings); false, *value untouched, for another text.
template <typename Enum, std::size_t N>
bool ValueOf(const EnumName<Enum> (&names)[N], const std::string& text, Enum* value) {
  for (const EnumName<Enum>& entry : names) {
    if (text == entry.name) {
      *value = entry.value;
      return true;
    }
  }
  return false;
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_ENUM_NAMES_H_
