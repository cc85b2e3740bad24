// Helpers of the metrics-store fault, retry and load tests (issue 9): a
// free loopback port, deterministic metric points, a store + gRPC server
// that can be stopped and started again on the same port and database, and
// the exactly-once check of what a database holds against what was sent.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "libs/store/metrics_store.h"
#include "services/metrics_store/metrics_store_grpc.h"
#include "services/metrics_store/metrics_store_service.h"

namespace cosafe::services::fault_test {

// A 127.0.0.1 port nobody listens on (bound, then released).
inline int UnusedPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  ::close(fd);
  return port;
}

// The value stored for (key, step): a function of both, so that a point
// written under the wrong key or step is noticed.
inline double ValueOf(const std::string& key, int64_t step) {
  return static_cast<double>(step) * 0.25 + static_cast<double>(key.size());
}

// `count` points of `key` from step `first` on.
inline std::vector<store::MetricPoint> Points(const std::string& key, int64_t first,
                                              int64_t count) {
  std::vector<store::MetricPoint> points;
  points.reserve(static_cast<size_t>(count));
  for (int64_t i = 0; i < count; ++i) {
    const int64_t step = first + i;
    points.push_back({key, step, 1'700'000'000'000 + step, ValueOf(key, step)});
  }
  return points;
}

// "" when `store` holds for `run` exactly the steps 0..steps_per_key[key]-1
// of every key, once each, with ValueOf's values; else the first problem.
inline std::string CheckExactlyOnce(store::MetricsStore& store, const std::string& run,
                                    const std::map<std::string, int64_t>& steps_per_key) {
  auto keys = store.MetricKeys(run);
  if (!keys.ok()) return keys.status().ToString();
  if (keys->size() != steps_per_key.size()) {
    return absl::StrCat("run ", run, " has ", keys->size(), " keys, expected ",
                        steps_per_key.size());
  }
  for (const auto& [key, steps] : steps_per_key) {
    auto series = store.QueryMetrics(run, key);
    if (!series.ok()) return series.status().ToString();
    if (static_cast<int64_t>(series->size()) != steps) {
      return absl::StrCat(key, ": ", series->size(), " points, expected ", steps);
    }
    for (int64_t i = 0; i < steps; ++i) {
      const size_t at = static_cast<size_t>(i);
      if (series->steps[at] != i) return absl::StrCat(key, ": point ", i, " has step ", series->steps[at]);
      if (series->values[at] != ValueOf(key, i)) {
        return absl::StrCat(key, ": step ", i, " has value ", series->values[at]);
      }
    }
  }
  return "";
}

// A MetricsStoreService and its gRPC server on 127.0.0.1:port, which Stop()
// takes down (server, then the service, closing the database) and Start()
// brings up again on the same port and database: an in-process restart.
class RestartableStore {
 public:
  RestartableStore(std::string db_path, int port, store::StoreOptions store_options = {})
      : db_path_(std::move(db_path)), port_(port), store_options_(store_options) {}
  ~RestartableStore() { Stop(); }

  absl::Status Start() {
    MetricsStoreOptions o;
    o.db_path = db_path_;
    o.store = store_options_;
    auto service = MetricsStoreService::Create(o);
    if (!service.ok()) return service.status();
    service_ = std::move(*service);
    if (absl::Status s = service_->Start(); !s.ok()) return s;
    MetricsStoreGrpcOptions g;
    g.listen = absl::StrCat("127.0.0.1:", port_);
    g.shutdown_grace_ms = 100;
    auto server = MetricsStoreGrpcServer::Create(service_.get(), g);
    if (!server.ok()) return server.status();
    server_ = std::move(*server);
    return server_->Start();
  }
  void Stop() {
    if (server_) server_->Stop();
    server_.reset();
    if (service_) service_->Stop();
    service_.reset();
  }

  store::StoreOptions& store_options() { return store_options_; }
  store::MetricsStore& store() { return service_->store(); }
  std::string address() const { return absl::StrCat("127.0.0.1:", port_); }
  int port() const { return port_; }

 private:
  const std::string db_path_;
  const int port_;
  store::StoreOptions store_options_;
  std::unique_ptr<MetricsStoreService> service_;
  std::unique_ptr<MetricsStoreGrpcServer> server_;
};

}  // namespace cosafe::services::fault_test
