// The bearer token check: "authorization: Bearer <token>", compared in a
// time that does not depend on where a wrong token first differs.
#pragma once

#include <string>
#include <string_view>

namespace graspd {

class BearerAuth {
 public:
  // token empty: no authentication, every call is allowed.
  explicit BearerAuth(std::string token);

  bool enabled() const { return !expected_.empty(); }
  // Whether the header's value is exactly "Bearer <token>".
  bool Allows(std::string_view authorization) const;

 private:
  std::string expected_;  // "Bearer <token>", or empty
};

// a == b in a time that depends only on their lengths.
bool ConstantTimeEquals(std::string_view a, std::string_view b);

}  // namespace graspd
