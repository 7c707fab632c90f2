#include "live_view_policy.h"

#include <algorithm>
#include <sstream>

namespace graspd {
namespace {

std::string Trimmed(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  const size_t e = s.find_last_not_of(" \t/");
  return s.substr(b, e - b + 1);
}

}  // namespace

LiveViewPolicy::LiveViewPolicy(const std::string& origins, bool grpc_tls) : grpc_tls_(grpc_tls) {
  std::stringstream in(origins);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (const std::string o = Trimmed(item); !o.empty()) origins_.push_back(o);
  }
}

bool LiveViewPolicy::Configured(std::string_view origin) const {
  return std::find(origins_.begin(), origins_.end(), origin) != origins_.end();
}

bool LiveViewPolicy::OriginAllowed(std::string_view origin, std::string_view host) const {
  if (origin.empty()) return true;  // not from a browser's page
  // The live view is served over plain HTTP, so its own origin is http://.
  if (!host.empty() && origin == "http://" + std::string(host)) return true;
  return Configured(origin);
}

bool LiveViewPolicy::TokenAllowedFrom(std::string_view remote_address) const {
  return !grpc_tls_ || IsLoopback(remote_address);
}

bool IsLoopback(std::string_view address) {
  if (address.rfind("::ffff:", 0) == 0) address.remove_prefix(7);
  return address == "::1" || address.rfind("127.", 0) == 0;
}

}  // namespace graspd
