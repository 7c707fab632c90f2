// Who may drive the live view. A page of another origin may not (a
// browser sends a simple POST cross-origin without asking first, so the
// Origin header is checked, not only answered), unless --live-view-origins
// names it; and with TLS on for gRPC, a bearer token is not taken over the
// plain-HTTP port from off this host, where it would travel in the clear.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace graspd {

class LiveViewPolicy {
 public:
  // origins: comma-separated, e.g. "https://ops.example,http://localhost:3000".
  LiveViewPolicy(const std::string& origins, bool grpc_tls);

  // origin: the Origin header ("" when absent, as from curl or graspctl);
  // host: the Host header. Same origin, or a configured one.
  bool OriginAllowed(std::string_view origin, std::string_view host) const;
  // A configured origin (answered with Access-Control-Allow-Origin).
  bool Configured(std::string_view origin) const;
  // Whether a bearer token may be accepted from this peer address.
  bool TokenAllowedFrom(std::string_view remote_address) const;

 private:
  std::vector<std::string> origins_;
  bool grpc_tls_;
};

// 127.0.0.0/8, ::1 or ::ffff:127.x.y.z.
bool IsLoopback(std::string_view address);

}  // namespace graspd
