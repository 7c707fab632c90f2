#include "bearer_auth.h"

namespace graspd {

bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  // Every byte of a is looked at whatever b holds; a differing length is
  // folded into the result instead of returning early.
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < a.size(); ++i) {
    const unsigned char other = b.empty() ? 0 : static_cast<unsigned char>(b[i % b.size()]);
    diff |= static_cast<unsigned char>(a[i]) ^ other;
  }
  return diff == 0;
}

BearerAuth::BearerAuth(std::string token)
    : expected_(token.empty() ? std::string() : "Bearer " + token) {}

bool BearerAuth::Allows(std::string_view authorization) const {
  return !enabled() || ConstantTimeEquals(expected_, authorization);
}

}  // namespace graspd
