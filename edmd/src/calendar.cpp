#include "calendar.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace edmd {

namespace {
// Sizing: ~32 events per bucket keeps the heap small; the ring spans ~8 mean times to a
// sphere's next event, so few keys overflow. Both only change the cost (see calendar.h).
constexpr double kPerBucket = 32.0;
constexpr double kHorizon = 8.0;
}  // namespace

void Calendar::begin(std::size_t n) {
    key_.assign(n, std::numeric_limits<double>::infinity());
    where_.assign(n, kOverflow);
    pos_.assign(n, 0);
    next_.assign(n, -1);
    prev_.assign(n, -1);
    bulk_ = true;
}

std::int64_t Calendar::bucket(double key) const {
    double x = (key - base_) * inv_dt_;  // monotone in key: rounding never reorders
    if (!(x < 9e18)) return kNever;      // infinite (or beyond any ring)
    return static_cast<std::int64_t>(std::floor(x));
}

void Calendar::finish(double now) {
    bulk_ = false;
    // The bucket width from the median time to a sphere's next event: robust to the few
    // spheres with nothing ahead (a flight above the bed, a sphere at rest).
    std::vector<double> ahead;
    ahead.reserve(key_.size());
    for (double k : key_)
        if (std::isfinite(k)) ahead.push_back(std::max(0.0, k - now));
    base_ = now;
    inv_dt_ = 0.0;  // no finite key, or all due now: one bucket, the calendar is a heap
    nb_ = 1;
    if (!ahead.empty()) {
        auto mid = ahead.begin() + static_cast<std::ptrdiff_t>(ahead.size() / 2);
        std::nth_element(ahead.begin(), mid, ahead.end());
        double mean_time = *mid / std::log(2.0);  // of an exponential with that median
        double n = static_cast<double>(ahead.size());
        double dt = kPerBucket * mean_time / n;
        if (dt > 0.0 && std::isfinite(dt)) {
            inv_dt_ = 1.0 / dt;
            nb_ = std::max<std::int64_t>(4, static_cast<std::int64_t>(std::ceil(kHorizon * n / kPerBucket)));
        }
    }
    cur_ = 0;
    sweep_ = kNever;
    ring_ = over_finite_ = 0;
    head_.assign(static_cast<std::size_t>(nb_) + 1, -1);
    heap_.clear();
    for (std::size_t i = 0; i < key_.size(); ++i) file(static_cast<int>(i), bucket(key_[i]));
}

void Calendar::link(int i, int list) {
    where_[i] = list;
    int& head = head_[list == kOverflow ? static_cast<std::size_t>(nb_) : static_cast<std::size_t>(list)];
    prev_[i] = -1;
    next_[i] = head;
    if (head >= 0) prev_[head] = i;
    head = i;
}

void Calendar::unlink(int i) {
    int list = where_[i];
    int& head = head_[list == kOverflow ? static_cast<std::size_t>(nb_) : static_cast<std::size_t>(list)];
    if (prev_[i] >= 0) next_[prev_[i]] = next_[i]; else head = next_[i];
    if (next_[i] >= 0) prev_[next_[i]] = prev_[i];
}

void Calendar::file(int i, std::int64_t b) {
    if (b <= cur_) {
        heap_push(i);
    } else if (b - cur_ < nb_) {
        link(i, static_cast<int>(b % nb_));
        ++ring_;
    } else {
        link(i, kOverflow);
        sweep_ = std::min(sweep_, b);
        if (std::isfinite(key_[i])) ++over_finite_;
    }
}

void Calendar::unfile(int i) {
    int w = where_[i];
    if (w == kHeap) {
        heap_remove(i);
        return;
    }
    unlink(i);
    if (w == kOverflow) {
        if (std::isfinite(key_[i])) --over_finite_;
    } else {
        --ring_;
    }
}

void Calendar::set(int i, double key) {
    if (bulk_) {
        key_[i] = key;
        return;
    }
    std::int64_t b = bucket(key);
    if (where_[i] == kHeap && b <= cur_) {  // stays near: sift in place
        key_[i] = key;
        sift(static_cast<std::size_t>(pos_[i]), Node{key, i});
        return;
    }
    unfile(i);
    key_[i] = key;
    file(i, b);
}

void Calendar::sweep() {
    sweep_ = kNever;
    for (int i = head_[static_cast<std::size_t>(nb_)]; i >= 0;) {
        int next = next_[i];
        std::int64_t b = bucket(key_[i]);
        if (b - cur_ < nb_) {
            unlink(i);
            if (std::isfinite(key_[i])) --over_finite_;
            file(i, b);
        } else {
            sweep_ = std::min(sweep_, b);
        }
        i = next;
    }
}

void Calendar::advance() {
    ++cur_;
    if (cur_ >= sweep_) sweep();
    std::size_t slot = static_cast<std::size_t>(cur_ % nb_);
    for (int i = head_[slot]; i >= 0;) {
        int next = next_[i];
        --ring_;
        heap_push(i);
        i = next;
    }
    head_[slot] = -1;
}

int Calendar::top() {
    for (;;) {
        if (!heap_.empty()) return heap_[0].index;
        if (ring_ + over_finite_ == 0) return 0;  // nothing can ever happen
        if (ring_ == 0) {
            // only the overflow is left (a long quiet stretch, or keys beyond any ring):
            // size the buckets afresh from the earliest key on
            double now = std::numeric_limits<double>::infinity();
            for (double k : key_) now = std::min(now, k);
            finish(now);
            continue;
        }
        advance();
    }
}

// ---- the near-future heap: hole-based sifting, nodes carry their keys ----

void Calendar::heap_push(int i) {
    where_[i] = kHeap;
    heap_.push_back(Node{key_[i], i});
    sift(heap_.size() - 1, heap_.back());
}

void Calendar::heap_remove(int i) {
    std::size_t k = static_cast<std::size_t>(pos_[i]);
    Node last = heap_.back();
    heap_.pop_back();
    if (k < heap_.size()) sift(k, last);
}

void Calendar::sift(std::size_t k, Node node) {
    const std::size_t n = heap_.size();
    auto move = [&](std::size_t to, std::size_t from) {
        heap_[to] = heap_[from];
        pos_[heap_[to].index] = static_cast<int>(to);
    };
    while (k > 0) {
        std::size_t parent = (k - 1) / 2;
        if (!less(node, heap_[parent])) break;
        move(k, parent);
        k = parent;
    }
    for (std::size_t l = 2 * k + 1; l < n; l = 2 * k + 1) {
        std::size_t m = l + static_cast<std::size_t>(l + 1 < n && less(heap_[l + 1], heap_[l]));
        if (!less(heap_[m], node)) break;
        move(k, m);
        k = m;
    }
    heap_[k] = node;
    pos_[node.index] = static_cast<int>(k);
}

}  // namespace edmd
