// dump_fixture FILE.vdb > FILE.json -- reference values of a Blender (mantaflow) OpenVDB
// liquid cache file, for the l0flow reader tests.
// g++ -O1 -std=c++17 dump_fixture.cpp -o dump_fixture -lopenvdb -ltbb -lImath-3_1
// Grids are listed in file order. For float/int32/vec3s grids: the sum of all values read
// with an accessor over [0,res)^3 (res = file_base_resolution) and the value at
// (res/2, res/2, res/4). For the point grid: mantaflow positions pos = world / file_voxel_size
// with world = transform.indexToWorld(coord + P), as mantaflow's reader does, stored as float.
#include <openvdb/openvdb.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/points/PointCount.h>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>
using namespace openvdb;

static std::string q(const std::string& s) { return "\"" + s + "\""; }
static std::string d(double v) { char b[64]; std::snprintf(b, sizeof b, "%.17g", v); return b; }
static std::string f(float v) { char b[64]; std::snprintf(b, sizeof b, "%.9g", (double)v); return b; }
template <class V> static std::string v3(const V& v, std::string (*g)(float)) {
  return "[" + g(v[0]) + ", " + g(v[1]) + ", " + g(v[2]) + "]";
}
static std::string dv(const Vec3d& v) { return "[" + d(v[0]) + ", " + d(v[1]) + ", " + d(v[2]) + "]"; }

// The grids' on-disk type names (with the _HalfFloat suffix where present), in file order.
static std::vector<std::pair<std::string, std::string>> fileOrder(const char* path) {
  std::ifstream is(path, std::ios::binary);
  int64_t magic; uint32_t ver, maj, min; char hasOffsets; char uuid[36];
  is.read((char*)&magic, 8); is.read((char*)&ver, 4); is.read((char*)&maj, 4);
  is.read((char*)&min, 4); is.read(&hasOffsets, 1); is.read(uuid, 36);
  io::setVersion(is, VersionId(maj, min), ver);
  MetaMap meta; meta.readMeta(is);
  int32_t n; is.read((char*)&n, 4);
  std::vector<std::pair<std::string, std::string>> out;
  for (int i = 0; i < n; ++i) {
    io::GridDescriptor gd; gd.read(is);
    out.emplace_back(gd.gridName(), gd.gridType() + (gd.saveFloatAsHalf() ? "_HalfFloat" : ""));
    is.seekg(gd.getEndPos());
  }
  return out;
}

template <class G> static void dense(const G& g, const Vec3i& res, std::string& s) {
  using T = typename G::ValueType;
  auto acc = g.getConstAccessor();
  constexpr bool vec = VecTraits<T>::IsVec;
  double sum[3] = {0, 0, 0};
  for (int i = 0; i < res[0]; ++i) for (int j = 0; j < res[1]; ++j) for (int k = 0; k < res[2]; ++k) {
    T v = acc.getValue(Coord(i, j, k));
    if constexpr (vec) { for (int c = 0; c < 3; ++c) sum[c] += v[c]; } else sum[0] += v;
  }
  T at = acc.getValue(Coord(res[0] / 2, res[1] / 2, res[2] / 4));
  if constexpr (vec) {
    s += ",\n   \"sum\": " + dv(Vec3d(sum[0], sum[1], sum[2]));
    s += ",\n   \"value_at\": {\"ijk\": [" + std::to_string(res[0] / 2) + ", " + std::to_string(res[1] / 2) +
         ", " + std::to_string(res[2] / 4) + "], \"value\": " + v3(at, f) + "}";
    s += ",\n   \"background\": " + v3(g.background(), f);
  } else {
    s += ",\n   \"sum\": " + d(sum[0]);
    s += ",\n   \"value_at\": {\"ijk\": [" + std::to_string(res[0] / 2) + ", " + std::to_string(res[1] / 2) +
         ", " + std::to_string(res[2] / 4) + "], \"value\": " + (std::is_integral<T>::value ? std::to_string((long)at) : f((float)at)) + "}";
    s += ",\n   \"background\": " + (std::is_integral<T>::value ? std::to_string((long)g.background()) : f((float)g.background()));
  }
}

static void pointsInfo(const points::PointDataGrid& g, float voxelSize, std::string& s) {
  const auto& tree = g.tree();
  s += ",\n   \"point_count\": " + std::to_string(points::pointCount(tree));
  s += ",\n   \"leaf_count\": " + std::to_string(tree.leafCount());
  auto leaf0 = tree.cbeginLeaf();
  s += ",\n   \"attributes\": [";
  if (leaf0) {
    const auto& desc = leaf0->attributeSet().descriptor();
    std::vector<std::string> names(desc.size());
    for (const auto& kv : desc.map()) names[kv.second] = kv.first;
    for (size_t i = 0; i < desc.size(); ++i) {
      auto t = desc.type(i);
      s += std::string(i ? ", " : "") + "{\"name\": " + q(names[i]) + ", \"type\": " + q(t.first) +
           ", \"codec\": " + q(t.second) + "}";
    }
  }
  s += "]";
  Vec3d sp(0), su(0); double sU = 0; int shown = 0;
  std::string first;
  for (auto l = tree.cbeginLeaf(); l; ++l) {
    points::AttributeHandle<Vec3s> P(l->constAttributeArray("P"));
    points::AttributeHandle<int> U(l->constAttributeArray("U"));
    points::AttributeHandle<Vec3s> V(l->constAttributeArray("particles_velocity"));
    for (auto ii = l->beginIndexOn(); ii; ++ii) {
      Coord c = ii.getCoord(); Vec3s p = P.get(*ii); int u = U.get(*ii); Vec3s v = V.get(*ii);
      Vec3d w = g.transform().indexToWorld(p + c.asVec3d());
      Vec3s pos = Vec3s(w / double(voxelSize));
      for (int k = 0; k < 3; ++k) { sp[k] += pos[k]; su[k] += v[k]; }
      sU += u;
      if (shown < 5) {
        first += std::string(shown ? ",\n    " : "\n    ") + "{\"coord\": [" + std::to_string(c[0]) + ", " +
                 std::to_string(c[1]) + ", " + std::to_string(c[2]) + "], \"P\": " + v3(p, f) +
                 ", \"pos\": " + v3(pos, f) + ", \"U\": " + std::to_string(u) +
                 ", \"particles_velocity\": " + v3(v, f) + "}";
        ++shown;
      }
    }
  }
  s += ",\n   \"first_points\": [" + first + "]";
  s += ",\n   \"sum_pos\": " + dv(sp) + ",\n   \"sum_U\": " + d(sU) + ",\n   \"sum_particles_velocity\": " + dv(su);
}

int main(int argc, char** argv) {
  if (argc != 2) { std::fprintf(stderr, "usage: dump_fixture FILE.vdb\n"); return 2; }
  initialize();
  points::TypedAttributeArray<int, points::TruncateCodec>::registerType();
  points::TypedAttributeArray<float, points::TruncateCodec>::registerType();
  points::TypedAttributeArray<Vec3s, points::TruncateCodec>::registerType();
  auto order = fileOrder(argv[1]);
  io::File file(argv[1]); file.open(false);
  std::string s = "{\n \"file_version\": " + std::to_string(file.fileVersion()) +
                  ",\n \"library_version\": " + q(std::to_string(file.libraryVersion().first) + "." +
                                                std::to_string(file.libraryVersion().second)) +
                  ",\n \"grids\": [";
  for (size_t gi = 0; gi < order.size(); ++gi) {
    GridBase::Ptr g = file.readGrid(order[gi].first);
    Vec3i res = g->metaValue<Vec3i>("file_base_resolution");
    float vs = g->metaValue<float>("file_voxel_size");
    s += std::string(gi ? "," : "") + "\n  {\"name\": " + q(g->getName()) + ",\n   \"type\": " + q(order[gi].second) +
         ",\n   \"class\": " + q(GridBase::gridClassToString(g->getGridClass())) +
         ",\n   \"active_voxel_count\": " + std::to_string(g->activeVoxelCount()) +
         ",\n   \"file_base_resolution\": [" + std::to_string(res[0]) + ", " + std::to_string(res[1]) + ", " +
         std::to_string(res[2]) + "]" + ",\n   \"file_voxel_size\": " + f(vs) +
         ",\n   \"transform_voxel_size\": " + dv(g->transform().voxelSize()) +
         ",\n   \"file_compression\": " + q(g->metaValue<std::string>("file_compression"));
    if (auto p = gridPtrCast<FloatGrid>(g)) dense(*p, res, s);
    else if (auto p = gridPtrCast<Int32Grid>(g)) dense(*p, res, s);
    else if (auto p = gridPtrCast<Vec3SGrid>(g)) dense(*p, res, s);
    else if (auto p = gridPtrCast<points::PointDataGrid>(g)) pointsInfo(*p, vs, s);
    s += "}";
  }
  s += "\n ]\n}\n";
  std::fputs(s.c_str(), stdout);
  return 0;
}
