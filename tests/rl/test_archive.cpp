// Reading checkpoint archives without LibTorch's reader (otter_rl/archive.hpp): what
// OutputArchive writes reads back as LibTorch's InputArchive reads it, and each kind of stated size
// that runs past the bytes there (zip records, pickle strings, storages, tensors), each opcode or
// callable a checkpoint does not use, is refused as a CheckpointError naming the record, through
// decode_tensors too.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "otter_paths.hpp"  // OTTER_SOURCE_DIR
#include "otter_rl/archive.hpp"
#include "otter_rl/checkpoint.hpp"
#include "otter_rl/threads.hpp"

using namespace otter::rl;

namespace {

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const CheckpointError& e) {
    return e.what();
  }
  return "";
}

// A string of a literal's bytes, NULs included (without the terminating one).
template <std::size_t N>
std::string B(const char (&s)[N]) {
  return std::string(s, N - 1);
}

std::uint64_t le(const std::string& s, std::size_t at, int bytes) {
  std::uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= static_cast<std::uint64_t>(static_cast<unsigned char>(s[at + i])) << (8 * i);
  return v;
}
void put_le(std::string& s, std::size_t at, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) s[at + i] = static_cast<char>((v >> (8 * i)) & 0xff);
}

// A small archive as encode_tensors writes it, without the trailer.
std::string small_archive() {
  configure_threads(1);
  TensorDict d;
  d["a.weight"] = torch::arange(12, torch::kFloat32).reshape({3, 4});
  d["config"] = bytes_to_tensor("[train]\nseed = 1\n");
  const std::string sealed = encode_tensors(d);
  return sealed.substr(0, sealed.size() - 24);
}

// Offset of the central directory entry named `suffix` (its name ends so).
std::size_t central_entry(const std::string& zip, const std::string& suffix) {
  std::size_t eocd = zip.rfind(B("PK\x05\x06"));
  std::size_t at = le(zip, eocd + 16, 4);
  for (std::uint64_t e = 0, n = le(zip, eocd + 10, 2); e < n; ++e) {
    const std::size_t nl = le(zip, at + 28, 2), xl = le(zip, at + 30, 2), cl = le(zip, at + 32, 2);
    const std::string name = zip.substr(at + 46, nl);
    if (name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
      return at;
    at += 46 + nl + xl + cl;
  }
  ADD_FAILURE() << "no record " << suffix;
  return 0;
}

}  // namespace

namespace {

bool has(const std::string& msg, const std::string& part) { return msg.find(part) != std::string::npos; }

// The tensors of `bytes` as LibTorch's own reader (InputArchive, torch::jit::load) gives them.
TensorDict libtorch_read(const std::string& payload) {
  torch::serialize::InputArchive ar;
  ar.load_from(payload.data(), payload.size());
  TensorDict out;
  for (const auto& key : ar.keys()) {
    torch::Tensor t;
    ar.read(key, t);
    out.emplace(key, t);
  }
  return out;
}

void expect_same(const TensorDict& got, const TensorDict& want, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (const auto& [name, w] : want) {
    ASSERT_EQ(got.count(name), 1u) << what << ": " << name;
    const torch::Tensor& g = got.at(name);
    EXPECT_EQ(g.scalar_type(), w.scalar_type()) << name;
    EXPECT_EQ(g.sizes(), w.sizes()) << name;
    EXPECT_EQ(g.requires_grad(), w.requires_grad()) << name;
    EXPECT_TRUE(g.is_contiguous()) << name;
    if (w.nbytes() > 0) {  // an empty tensor's data pointer may be null, which memcmp may not get
      EXPECT_EQ(std::memcmp(g.data_ptr(), w.contiguous().data_ptr(), static_cast<std::size_t>(w.nbytes())), 0) << name;
    }
  }
}

// A zip of stored records (without LibTorch's zip64 records and alignment, which readers need not).
std::string make_zip(const std::vector<std::pair<std::string, std::string>>& recs) {
  std::string z, cd;
  for (const auto& [name, data] : recs) {
    const std::size_t off = z.size();
    std::string h(30, '\0'), c(46, '\0');
    put_le(h, 0, 0x04034b50, 4), put_le(h, 18, data.size(), 4), put_le(h, 22, data.size(), 4);
    put_le(h, 26, name.size(), 2);
    put_le(c, 0, 0x02014b50, 4), put_le(c, 20, data.size(), 4), put_le(c, 24, data.size(), 4);
    put_le(c, 28, name.size(), 2), put_le(c, 42, off, 4);
    z += h + name + data;
    cd += c + name;
  }
  std::string e(22, '\0');
  put_le(e, 0, 0x06054b50, 4), put_le(e, 8, recs.size(), 2), put_le(e, 10, recs.size(), 2);
  put_le(e, 12, cd.size(), 4), put_le(e, 16, z.size(), 4);
  return z + cd + e;
}

// read_archive's error on an archive of the pickle `pk` as "a/data.pkl" and the record
// "a/data/0" of three floats 1, 2, 3; "" when it reads.
std::string pickle_error(const std::string& pk) {
  const float f[3] = {1.f, 2.f, 3.f};
  const std::string zip = make_zip({{"a/data.pkl", pk}, {"a/data/0", std::string(reinterpret_cast<const char*>(f), 12)}});
  return error_of([&] { read_archive(zip.data(), zip.size(), "src"); });
}

std::string str(const std::string& s) {  // BINUNICODE
  std::string len(4, '\0');
  put_le(len, 0, s.size(), 4);
  return "X" + len + s;
}
std::string byte(int v) { return std::string(1, static_cast<char>(v)); }

// A module of one tensor "w" as OutputArchive pickles it: size elements of the storage `key` of
// `type` and numel elements, from `offset`.
std::string module_pickle(const std::string& type, const std::string& key, int numel, int size, int offset = 0) {
  return B("\x80\x02") + "c__torch__\nModule\n)" + B("\x81") + "}(" + str("w") + "ctorch._utils\n_rebuild_tensor_v2\n((" +
         str("storage") + "ctorch\n" + type + "\n" + str(key) + str("cpu") + "K" + byte(numel) + "tQK" + byte(offset) +
         "(K" + byte(size) + "t(K" + byte(1) + "t" + B("\x89") + "ccollections\nOrderedDict\n)RtRub.";
}

}  // namespace

TEST(Archive, WhatOutputArchiveWritesReadsBackAsLibTorchReadsIt) {
  configure_threads(1);
  TensorDict d;
  d["f32"] = torch::arange(12, torch::kFloat32).reshape({3, 4});
  d["f64"] = torch::tensor({1.5, -2.25}, torch::kFloat64);
  d["i64"] = torch::tensor({std::int64_t{1} << 40, std::int64_t{-7}}, torch::kInt64);
  d["u8"] = bytes_to_tensor(std::string("a\0b\nc", 5));
  d["b"] = torch::tensor({true, false, true});
  d["scalar"] = torch::tensor(3.0, torch::kFloat64);
  d["empty"] = torch::empty({0}, torch::kFloat32);
  d["empty2"] = torch::empty({2, 0}, torch::kFloat32);
  d["param"] = torch::randn({5}).set_requires_grad(true);
  const std::string sealed = encode_tensors(d);
  const std::string payload = sealed.substr(0, sealed.size() - 24);
  const TensorDict ours = read_archive(payload.data(), payload.size(), "mem");
  expect_same(ours, libtorch_read(payload), "LibTorch's reader");
  expect_same(ours, decode_tensors(sealed, "mem"), "decode_tensors");
  EXPECT_TRUE(torch::equal(ours.at("f32"), d.at("f32")));
  EXPECT_EQ(tensor_to_bytes(ours.at("u8")), std::string("a\0b\nc", 5));
  // Every tensor owns its storage: nothing refers into the bytes read.
  for (const auto& [name, t] : ours) EXPECT_EQ(t.storage().nbytes(), t.nbytes()) << name;
}

TEST(Archive, TheShippedPoliciesReadAsLibTorchReadsThem) {
  configure_threads(1);
  for (const char* m : {"case1.pt", "case2.pt", "case3_dvl.pt", "case3_unknown.pt", "case3_solid.pt", "case1_td3.pt", "case1_ddpg.pt"}) {
    const std::string path = std::string(OTTER_SOURCE_DIR) + "/models/" + m;
    std::ifstream in(path, std::ios::binary);
    ASSERT_TRUE(in) << path;
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string payload = bytes.substr(0, bytes.size() - 24);
    expect_same(load_tensors(path), libtorch_read(payload), path);
  }
}

TEST(Archive, AHandMadeModuleReads) {
  const float f[3] = {1.f, 2.f, 3.f};
  const std::string pk = module_pickle("FloatStorage", "0", 3, 3);
  const std::string zip = make_zip({{"a/data.pkl", pk}, {"a/data/0", std::string(reinterpret_cast<const char*>(f), 12)}});
  const TensorDict d = read_archive(zip.data(), zip.size(), "src");
  ASSERT_EQ(d.size(), 1u);
  EXPECT_TRUE(torch::equal(d.at("w"), torch::tensor({1.f, 2.f, 3.f})));
  EXPECT_EQ(pickle_error(pk), "");
  // Two elements from the second: a view inside the storage is fine.
  EXPECT_EQ(pickle_error(module_pickle("FloatStorage", "0", 3, 2, 1)), "");
}

TEST(Archive, APickleStringLongerThanItsRecordIsRefused) {
  // BINUNICODE of 1.8 GB in a 13-byte pickle: what the fuzzer found (LibTorch allocated it).
  std::string big = B("\x80\x02X\x05\x00\x00\x00hello.");
  EXPECT_TRUE(has(pickle_error(big), "'a/data.pkl' does not hold a module"));
  put_le(big, 3, 1828716560u, 4);
  EXPECT_EQ(pickle_error(big),
            "checkpoint 'src' is not a valid archive: pickle 'a/data.pkl': opcode 0x58 at offset 2 names 1828716560 "
            "bytes where 6 remain");
  // The 8-byte and 1-byte length forms, a cut-short fixed argument, a GLOBAL without its newline.
  EXPECT_TRUE(has(pickle_error(B("\x80\x04\x8d\xff\xff\xff\xff\xff\xff\xff\x7f" "abc.")),
                  "names 9223372036854775807 bytes"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02\x8c\x09" "abc.")), "names 9 bytes where 4 remain"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02J\x01\x02")), "ends inside its argument"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02" "ctorch\nFloatStorage")), "newline-terminated"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02N")), "comes without STOP"));
}

TEST(Archive, OnlyWhatACheckpointsPickleUsesIsRun) {
  EXPECT_TRUE(has(pickle_error(B("\x80\x02t.")), "opcode 0x74 at offset 2 has no MARK"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02R.")), "pops an empty stack"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02h\x05.")), "gets the memo entry 5, which was never put"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02(i__main__\nX\n.")), "opcode 0x69 at offset 3 is not one"));
  EXPECT_TRUE(has(pickle_error(B("\x80\x02\xff.")), "opcode 0xff at offset 2 is not one"));
  // No callable but the two a checkpoint uses, no object but the module.
  EXPECT_TRUE(has(pickle_error("\x80\x02" "cos\nsystem\n" + str("true") + B("\x85") + "R."),
                  "calls 'os system', which a checkpoint does not"));
  EXPECT_TRUE(has(pickle_error("\x80\x02" "cbuiltins\nobject\n)" + B("\x81") + "."), "makes an object other than"));
  // A module whose attribute is not a tensor.
  EXPECT_TRUE(has(pickle_error("\x80\x02" "c__torch__\nModule\n)" + B("\x81") + "}(" + str("w") + "K" + byte(1) + "ub."),
                  "has an attribute that is not a named tensor"));
}

TEST(Archive, AStorageOrTensorBeyondItsRecordIsRefused) {
  EXPECT_TRUE(has(pickle_error(module_pickle("FloatStorage", "0", 4, 4)),
                  "names a storage of 4 elements of 4 bytes in the record 'a/data/0' of 12 bytes"));
  EXPECT_TRUE(has(pickle_error(module_pickle("DoubleStorage", "0", 2, 2)), "of 8 bytes in the record"));
  EXPECT_TRUE(has(pickle_error(module_pickle("FloatStorage", "1", 1, 1)),
                  "names the storage '1', which the archive has no record of"));
  EXPECT_TRUE(has(pickle_error(module_pickle("FunnyStorage", "0", 1, 1)), "names the storage type 'torch FunnyStorage'"));
  EXPECT_TRUE(has(pickle_error(module_pickle("FloatStorage", "0", 3, 4)),
                  "rebuilds a tensor that reaches beyond its storage of 3 elements"));
  EXPECT_TRUE(has(pickle_error(module_pickle("FloatStorage", "0", 3, 3, 1)), "reaches beyond its storage"));
  // A reference of another shape (here a bare string) is not one a checkpoint makes.
  EXPECT_TRUE(has(pickle_error(B("\x80\x02X\x01\x00\x00\x00" "0Q.")),
                  "references something other than ('storage', type, key, location, numel)"));
}

TEST(Archive, DecodeRefusesAHugePickleString) {
  std::string zip = small_archive();
  const ZipRecords records = check_zip(zip.data(), zip.size(), "small");
  const std::size_t at = records.at("archive/data.pkl").data;
  const std::size_t x = zip.find('X', at);  // the first BINUNICODE
  ASSERT_NE(x, std::string::npos);
  put_le(zip, x + 1, 1828716560u, 4);
  const std::string msg = error_of([&] { decode_tensors(seal_payload(zip), "huge.pt"); });
  EXPECT_TRUE(has(msg, "checkpoint 'huge.pt' is not a valid archive: pickle 'archive/data.pkl': opcode 0x58 at offset "))
      << msg;
  EXPECT_TRUE(has(msg, "names 1828716560 bytes")) << msg;
}

TEST(Archive, DecodeRefusesATensorLargerThanItsRecord) {
  // The config text (17 bytes, numel BININT1 17 in its storage reference and in its size) made to
  // claim 255 bytes: LibTorch's reader would build the tensor, and reading it runs past the record.
  std::string zip = small_archive();
  const ZipRecord pkl = check_zip(zip.data(), zip.size(), "small").at("archive/data.pkl");
  int patched = 0;
  for (std::size_t i = pkl.data; i + 1 < pkl.data + pkl.size; ++i)
    if (zip[i] == 'K' && zip[i + 1] == '\x11') zip[i + 1] = '\xff', ++patched;
  ASSERT_EQ(patched, 2);
  const std::string msg = error_of([&] { decode_tensors(seal_payload(zip), "big.pt"); });
  EXPECT_TRUE(has(msg, "names a storage of 255 elements of 1 bytes in the record 'archive/data/1' of 17 bytes")) << msg;
}

TEST(Archive, ZipSizesBeyondTheArchiveAreRefused) {
  const std::string zip = small_archive();
  auto refused = [&](const std::string& bad, const std::string& what) {
    const std::string msg = error_of([&] { check_zip(bad.data(), bad.size(), "z.pt"); });
    EXPECT_NE(msg.find("checkpoint 'z.pt' is not a valid archive: " + what), std::string::npos) << what << " | " << msg;
    // decode_tensors refuses it the same way (after the trailer's checksum, which seal_payload makes right).
    EXPECT_NE(error_of([&] { decode_tensors(seal_payload(bad), "z.pt"); }).find(what), std::string::npos) << what;
  };
  const std::size_t c = central_entry(zip, "data/0");
  std::string bad = zip;
  put_le(bad, c + 24, 4000000000u, 4);  // a stored record that claims 4 GB extracted
  refused(bad, "stored record 'archive/data/0' claims 4000000000 bytes but holds 48");
  bad = zip;
  put_le(bad, c + 10, 8, 2);  // deflated, 48 bytes claiming 4 GB
  put_le(bad, c + 24, 4000000000u, 4);
  refused(bad, "deflated record 'archive/data/0' claims 4000000000 bytes from 48, more than deflate can expand");
  bad = zip;
  put_le(bad, c + 10, 12, 2);  // bzip2: miniz cannot read it
  refused(bad, "record 'archive/data/0' uses compression method 12");
  bad = zip;
  put_le(bad, c + 20, 4000000u, 4);  // stored size past the archive
  put_le(bad, c + 24, 4000000u, 4);
  refused(bad, "record 'archive/data/0' (4000000 bytes at");
  bad = zip;
  const std::size_t c1 = central_entry(zip, "data/1");
  put_le(bad, c1 + 42, le(zip, c + 42, 4), 4);  // two records at one offset
  refused(bad, "records 'archive/data/0' and 'archive/data/1' overlap");
  bad = zip;
  const std::size_t eocd = zip.rfind(B("PK\x05\x06"));
  // LibTorch writes zip64 records, whose values readers use: the central directory's offset there.
  const std::size_t locator = eocd - 20, rec = le(zip, locator + 8, 8);
  ASSERT_EQ(le(zip, locator, 4), 0x07064b50u);
  bad = zip;
  put_le(bad, rec + 48, 1u << 30, 8);
  refused(bad, "the central directory (");
  bad = zip;
  put_le(bad, rec + 32, 60000, 8);  // more entries than the directory holds
  refused(bad, "60000 entries do not fit");
  bad = zip;
  put_le(bad, locator + 8, zip.size(), 8);
  refused(bad, "the zip64 end-of-central-directory record lies outside the archive");
  bad = zip;
  put_le(bad, locator, 0, 4);  // no locator, and saturated 32-bit values
  put_le(bad, eocd + 16, 0xffffffffu, 4);
  refused(bad, "zip64 sizes without a zip64 locator");
  bad = zip.substr(0, eocd);
  refused(bad, "no end-of-central-directory record");
}

// The regression inputs of the fuzzer, each a 9 kB payload: data.pkl names a 1.8 GB string
// (LibTorch's reader took 14 s under ASan to allocate and clear it before failing), or the config
// text's storage claims 60000 bytes of a 1702-byte record (a heap overflow when read). Now clear
// errors.
TEST(Archive, TheFuzzersPayloadsAreClearErrors) {
  for (const auto& [file, what] :
       {std::pair<std::string, std::string>{"unpickler_huge_string.payload", "names 1828716560 bytes where"},
        {"unpickler_storage_overflow.payload", "names a storage of 60000 elements of 1 bytes in the record"}}) {
    const std::string path = std::string(OTTER_SOURCE_DIR) + "/fuzz/regressions/fuzz_checkpoint/" + file;
    std::ifstream in(path, std::ios::binary);
    ASSERT_TRUE(in) << path;
    const std::string payload((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string msg = error_of([&] { decode_tensors(seal_payload(payload), "fuzz.pt"); });
    EXPECT_TRUE(has(msg, what)) << file << ": " << msg;
  }
}
