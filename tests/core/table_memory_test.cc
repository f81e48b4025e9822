#include "../../core/src/table_memory.h"

#include <algorithm>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

namespace handlift::internal {
namespace {

constexpr size_t kMiB = size_t{1} << 20;

bool AllZero(const std::byte* p, size_t n) {
  return std::all_of(p, p + n, [](std::byte b) { return b == std::byte{0}; });
}

TEST(TableMemoryTest, BlocksAreAlignedZeroedAndDisjoint) {
  std::vector<std::pair<std::shared_ptr<std::byte>, size_t>> blocks;
  for (size_t bytes : {1, 10, 63, 64, 65, 180224, 180224, 4096, 1 << 20}) {
    auto p = AllocateTableMemory(bytes);
    ASSERT_NE(p, nullptr);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(p.get()) % 64, 0u) << bytes;
    EXPECT_TRUE(AllZero(p.get(), bytes)) << bytes;
    std::fill(p.get(), p.get() + bytes, std::byte{0xab});
    blocks.emplace_back(std::move(p), bytes);
  }
  std::sort(blocks.begin(), blocks.end(),
            [](const auto& a, const auto& b) { return a.first.get() < b.first.get(); });
  for (size_t i = 1; i < blocks.size(); ++i) {
    EXPECT_LE(blocks[i - 1].first.get() + blocks[i - 1].second, blocks[i].first.get());
  }
  // Writing one block left every other one as written.
  for (const auto& [p, n] : blocks) {
    EXPECT_TRUE(
        std::all_of(p.get(), p.get() + n, [](std::byte b) { return b == std::byte{0xab}; }));
  }
}

TEST(TableMemoryTest, ChunkIsUnmappedWithItsLastBlock) {
  const size_t before = LiveTableChunks();
  // Each 1.5 MiB block needs a chunk of its own.
  const size_t big = 3 * kMiB / 2;
  auto a = AllocateTableMemory(big);
  auto b = AllocateTableMemory(big);
  EXPECT_EQ(LiveTableChunks(), before + 2);
  a.reset();
  EXPECT_EQ(LiveTableChunks(), before + 1);
  auto b_copy = b;
  b.reset();  // a copy still holds b's chunk
  EXPECT_EQ(LiveTableChunks(), before + 1);
  b_copy.reset();
  EXPECT_EQ(LiveTableChunks(), before);
}

TEST(TableMemoryTest, FreedSlotsServeTheNextBlockOfTheirSizeZeroed) {
  const size_t before = LiveTableChunks();
  // A 128-cell table's block: eleven to a chunk.
  constexpr size_t kTable = 180224;
  std::vector<std::shared_ptr<std::byte>> blocks;
  for (int i = 0; i < 11; ++i) blocks.push_back(AllocateTableMemory(kTable));
  EXPECT_EQ(LiveTableChunks(), before + 1);
  blocks.push_back(AllocateTableMemory(kTable));
  EXPECT_EQ(LiveTableChunks(), before + 2);
  // A hole in the full chunk is filled before any chunk is mapped.
  std::byte* const hole = blocks[4].get();
  std::fill(hole, hole + kTable, std::byte{7});
  blocks[4].reset();
  auto again = AllocateTableMemory(kTable);
  EXPECT_EQ(again.get(), hole);
  EXPECT_TRUE(AllZero(again.get(), kTable));
  EXPECT_EQ(LiveTableChunks(), before + 2);
  // Another size gets chunks of its own.
  auto small = AllocateTableMemory(45056);
  EXPECT_EQ(LiveTableChunks(), before + 3);
  blocks.clear();
  again.reset();
  small.reset();
  EXPECT_EQ(LiveTableChunks(), before);
}

TEST(TableMemoryTest, BlocksLargerThanAChunkComeFromTheHeap) {
  const size_t before = LiveTableChunks();
  auto p = AllocateTableMemory(kTableChunkBytes + 1);
  ASSERT_NE(p, nullptr);
  EXPECT_EQ(LiveTableChunks(), before);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(p.get()) % 64, 0u);
  EXPECT_TRUE(AllZero(p.get(), kTableChunkBytes + 1));
}

TEST(TableMemoryTest, ConcurrentAllocationsNeverOverlap) {
  constexpr int kPerThread = 2000;
  constexpr size_t kBytes = 1000;
  std::vector<std::shared_ptr<std::byte>> got[2];
  std::vector<std::thread> threads;
  for (auto& out : got) {
    threads.emplace_back([&out] {
      for (int i = 0; i < kPerThread; ++i) out.push_back(AllocateTableMemory(kBytes));
    });
  }
  for (auto& t : threads) t.join();
  std::vector<const std::byte*> all;
  for (const auto& v : got)
    for (const auto& p : v) all.push_back(p.get());
  std::sort(all.begin(), all.end());
  for (size_t i = 1; i < all.size(); ++i) ASSERT_LE(all[i - 1] + kBytes, all[i]);
}

#if defined(__SANITIZE_ADDRESS__)
// The chunks are not the heap, so ASan knows their blocks only as this
// allocator tells it: a read past a table, or of a freed one, must still be
// caught.
TEST(TableMemoryDeathTest, AsanCatchesReadsPastABlockAndOfAFreedOne) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(
      {
        auto p = AllocateTableMemory(100);
        volatile std::byte b = p.get()[100];
        (void)b;
      },
      "use-after-poison");
  EXPECT_DEATH(
      {
        auto keep = AllocateTableMemory(100);  // keeps the chunk mapped
        auto p = AllocateTableMemory(100);
        std::byte* raw = p.get();
        p.reset();
        volatile std::byte b = raw[0];
        (void)b;
      },
      "use-after-poison");
}
#endif

// The kB of transparent huge pages backing the mapping that holds `p`.
long AnonHugeKbOfMappingAt(const void* p) {
  std::ifstream smaps("/proc/self/smaps");
  const auto addr = reinterpret_cast<uintptr_t>(p);
  std::string line;
  bool inside = false;
  while (std::getline(smaps, line)) {
    uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-') {
      inside = lo <= addr && addr < hi;
      continue;
    }
    if (inside && line.rfind("AnonHugePages:", 0) == 0) {
      std::istringstream kb(line.substr(14));
      long v = 0;
      kb >> v;
      return v;
    }
  }
  return -1;
}

TEST(TableMemoryTest, ChunksAreBackedByHugePagesWhereTheKernelOffersThem) {
  std::ifstream mode_file("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string mode;
  std::getline(mode_file, mode);
  if (mode.find("[always]") == std::string::npos && mode.find("[madvise]") == std::string::npos) {
    GTEST_SKIP() << "transparent huge pages are off here (" << (mode.empty() ? "no THP" : mode)
                 << "); the chunks are ordinary pages";
  }
  // A block that fills most of a fresh chunk, touched the way a table
  // build does.
  auto p = AllocateTableMemory(kTableChunkBytes - 4096);
  std::fill(p.get(), p.get() + kTableChunkBytes - 4096, std::byte{1});
  EXPECT_GE(AnonHugeKbOfMappingAt(p.get()), 2048)
      << "THP mode '" << mode << "', yet the chunk is not on a huge page";
}

}  // namespace
}  // namespace handlift::internal
