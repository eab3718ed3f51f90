// Writes a PointDataGrid as mantaflow's exportVDB does (NullCodec, P + U + particles_velocity),
// from points given in cells (stdin: n, then x y z flag vx vy vz per line), voxel size argv[2],
// compression argv[3] (zip|none|blosc), to argv[1].
#include <openvdb/openvdb.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointCount.h>
#include <iostream>
using namespace openvdb;
int main(int argc, char** argv) {
  initialize();
  float vs = std::stof(argv[2]);
  std::string comp = argv[3];
  int n; std::cin >> n;
  std::vector<Vec3s> pos; std::vector<int> flags; std::vector<Vec3s> vel;
  for (int i = 0; i < n; ++i) { float x,y,z,a,b,c; int f; std::cin >> x >> y >> z >> f >> a >> b >> c;
    pos.push_back(Vec3s(x*vs, y*vs, z*vs)); flags.push_back(f); vel.push_back(Vec3s(a,b,c)); }
  points::PointAttributeVector<Vec3s> pw(pos);
  auto xf = math::Transform::createLinearTransform(vs);
  auto idx = tools::createPointIndexGrid<tools::PointIndexGrid>(pw, *xf);
  auto g = points::createPointDataGrid<points::NullCodec, points::PointDataGrid>(*idx, pw, *xf);
  points::appendAttribute(g->tree(), "U", points::TypedAttributeArray<int, points::NullCodec>::attributeType());
  points::PointAttributeVector<int> fw(flags);
  points::populateAttribute<points::PointDataTree, tools::PointIndexTree, points::PointAttributeVector<int>>(g->tree(), idx->tree(), "U", fw);
  points::appendAttribute(g->tree(), "particles_velocity", points::TypedAttributeArray<Vec3s, points::NullCodec>::attributeType());
  points::PointAttributeVector<Vec3s> vw(vel);
  points::populateAttribute<points::PointDataTree, tools::PointIndexTree, points::PointAttributeVector<Vec3s>>(g->tree(), idx->tree(), "particles_velocity", vw);
  g->setName("particles");
  g->setTransform(math::Transform::createLinearTransform(vs));
  g->insertMeta("file_base_resolution", Vec3IMetadata(Vec3i(16,16,16)));
  g->insertMeta("file_voxel_size", FloatMetadata(vs));
  io::File f(argv[1]);
  f.setCompression(comp == "zip" ? io::COMPRESS_ZIP : comp == "blosc" ? io::COMPRESS_BLOSC : io::COMPRESS_NONE);
  GridPtrVec v; v.push_back(g); f.write(v); f.close();
  std::cerr << "wrote " << points::pointCount(g->tree()) << " points in " << g->tree().leafCount() << " leaves\n";
}
