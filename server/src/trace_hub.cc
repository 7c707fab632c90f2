#include "trace_hub.h"

#include <algorithm>

namespace graspd {

TraceHub::TraceHub(Metrics* metrics, int max_watchers)
    : metrics_(metrics), max_watchers_(max_watchers) {}

bool TraceHub::Watcher::Wants(const std::string& grasp_id) {
  if (grasp_id.compare(0, prefix_.size(), prefix_) != 0) return false;
  if (sample_fraction_ <= 0) return true;
  credit_ += sample_fraction_;
  if (credit_ < 1.0 - 1e-9) return false;
  credit_ = std::max(0.0, credit_ - 1.0);
  return true;
}

bool TraceHub::Watcher::Push(const EventPtr& event) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return true;
    if (queue_.size() >= kQueueEvents) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return false;
    }
    queue_.push_back(event);
    queued_.store(queue_.size(), std::memory_order_relaxed);
  }
  ready_.notify_one();
  return true;
}

bool TraceHub::Watcher::Take(std::vector<EventPtr>* out, std::chrono::milliseconds wait) {
  out->clear();
  std::unique_lock<std::mutex> lock(mutex_);
  ready_.wait_for(lock, wait, [this] { return !queue_.empty() || closed_; });
  out->assign(queue_.begin(), queue_.end());
  queue_.clear();
  queued_.store(0, std::memory_order_relaxed);
  return !(closed_ && out->empty());
}

void TraceHub::Watcher::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
  }
  ready_.notify_all();
}

TraceHub::Subscription& TraceHub::Subscription::operator=(Subscription&& other) noexcept {
  if (this != &other) {
    if (hub_ != nullptr && watcher_) hub_->Remove(watcher_);
    hub_ = other.hub_;
    watcher_ = std::move(other.watcher_);
    other.hub_ = nullptr;
  }
  return *this;
}

TraceHub::Subscription::~Subscription() {
  if (hub_ != nullptr && watcher_) hub_->Remove(watcher_);
}

TraceHub::Subscription TraceHub::Subscribe(const std::string& prefix, double sample_fraction,
                                           std::string* error, bool* draining) {
  std::lock_guard<std::mutex> lock(mutex_);
  *draining = closed_;
  if (closed_) {
    *error = "graspd is draining; retry elsewhere";
    return Subscription();
  }
  if (static_cast<int>(watchers_.size()) >= max_watchers_) {
    *error = "server at capacity (" + std::to_string(max_watchers_) + " watchers, --max-watchers)";
    return Subscription();
  }
  auto watcher = std::make_shared<Watcher>(prefix, sample_fraction);
  watchers_.push_back(watcher);
  watchers_count_.store(static_cast<int>(watchers_.size()), std::memory_order_relaxed);
  metrics_->SetTraceWatchers(static_cast<int>(watchers_.size()));
  return Subscription(this, std::move(watcher));
}

void TraceHub::Remove(const std::shared_ptr<Watcher>& watcher) {
  // A call still holding it then pushes nothing more into it.
  watcher->Close();
  std::lock_guard<std::mutex> lock(mutex_);
  watchers_.erase(std::remove(watchers_.begin(), watchers_.end(), watcher), watchers_.end());
  watchers_count_.store(static_cast<int>(watchers_.size()), std::memory_order_relaxed);
  metrics_->SetTraceWatchers(static_cast<int>(watchers_.size()));
}

void TraceHub::CloseAll() {
  std::lock_guard<std::mutex> lock(mutex_);
  closed_ = true;
  for (const auto& w : watchers_) w->Close();
}

TraceHub::Call TraceHub::BeginWatched(const char* rpc, const std::string& grasp_id) {
  Call call;
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& w : watchers_) {
    if (w->Wants(grasp_id)) call.watchers_.push_back(w);
  }
  if (call.watchers_.empty()) return call;
  call.hub_ = this;
  call.rpc_ = rpc;
  call.grasp_id_ = grasp_id;
  call.call_id_ = next_call_id_++;
  return call;
}

void TraceHub::Call::Publish(grasp::v1::TraceEvent* event) const {
  event->set_grasp_id(grasp_id_);
  event->set_call_id(call_id_);
  event->set_rpc(rpc_);
  // One copy of the event, shared by every watcher's queue.
  const EventPtr shared = std::make_shared<const grasp::v1::TraceEvent>(std::move(*event));
  for (const auto& w : watchers_) {
    if (!w->Push(shared)) hub_->metrics_->CountTraceEventDropped();
  }
}

bool TraceHub::Call::AnyRoom() const {
  for (const auto& w : watchers_) {
    if (w->HasRoom()) return true;
  }
  return false;
}

void TraceHub::Call::DropAll() const {
  for (const auto& w : watchers_) {
    w->dropped_.fetch_add(1, std::memory_order_relaxed);
    hub_->metrics_->CountTraceEventDropped();
  }
}

void TraceHub::Call::Result(const grasp::v1::SolveResponse& response) const {
  if (watchers_.empty()) return;
  grasp::v1::TraceEvent event;
  *event.mutable_event()->mutable_result() = response;
  Publish(&event);
}

}  // namespace graspd
