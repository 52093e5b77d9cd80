// The event calendar: one key per sphere (the time of its next event), ordered by
// (key, sphere index), after Paul's hybrid calendar (J. Comput. Phys. 221, 615 (2007)) as
// used by Smallenburg (Eur. Phys. J. E 45, 22 (2022)): a small binary heap holds the near
// future, unsorted buckets of width dt the rest, an overflow list what lies beyond the
// ring of buckets. Most re-keyed spheres land in a bucket in O(1) instead of sifting
// through a heap of all N.
//
// The order is exact: a key's bucket is a monotone function of the key, so every key in
// the heap precedes every key outside it, and the heap orders by (key, index). The sphere
// returned by top() is therefore the one a binary heap over all spheres would return, for
// any bucket width: the width changes the cost, never the trajectory.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace edmd {

class Calendar {
public:
    // Bulk loading: after begin(n), set() only records keys; finish(now) sizes the buckets
    // from the recorded keys and files every sphere.
    void begin(std::size_t n);
    void finish(double now);
    void set(int i, double key);
    // The sphere with the least (key, index); with no finite key left, any sphere.
    int top();

private:
    struct Node { double key; int index; };
    static constexpr int kHeap = -1, kOverflow = -2;
    static constexpr std::int64_t kNever = INT64_MAX;  // the bucket of an infinite key

    std::vector<double> key_;
    std::vector<int> where_;          // ring slot, kHeap or kOverflow
    std::vector<int> pos_;            // position in heap_ (where_ == kHeap)
    std::vector<int> next_, prev_;    // intrusive lists of the ring slots and the overflow
    std::vector<int> head_;           // nb_ ring slots, then the overflow list
    std::vector<Node> heap_;
    double base_ = 0.0, inv_dt_ = 0.0;
    std::int64_t cur_ = 0;            // the heap holds every key of bucket <= cur_
    std::int64_t sweep_ = kNever;     // no overflow key has a bucket below this
    std::int64_t nb_ = 1;
    std::size_t ring_ = 0;            // keys in the ring's buckets (all finite)
    std::size_t over_finite_ = 0;     // finite keys in the overflow
    bool bulk_ = false;

    std::int64_t bucket(double key) const;
    void file(int i, std::int64_t b); // into the heap, a ring slot or the overflow (b: its bucket)
    void unfile(int i);
    void link(int i, int list);
    void unlink(int i);
    void sweep();                     // move overflow keys that came into the ring's reach
    void advance();                   // the next bucket becomes the heap's
    static bool less(const Node& a, const Node& b) {
        return a.key < b.key || (a.key == b.key && a.index < b.index);
    }
    void heap_push(int i);
    void heap_remove(int i);
    void sift(std::size_t k, Node node);
};

}  // namespace edmd
