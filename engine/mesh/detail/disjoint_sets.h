#pragma once
// Internal to the engine (mesh components, fea support check): union-find over element indices.

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <vector>

namespace castforge::mesh::detail {

// Union-find with path halving; union by smaller index keeps the result independent of visit order.
struct DisjointSets {
  std::vector<uint32_t> parent;
  explicit DisjointSets(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t find(uint32_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void unite(uint32_t a, uint32_t b) {
    a = find(a);
    b = find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
};

}  // namespace castforge::mesh::detail
