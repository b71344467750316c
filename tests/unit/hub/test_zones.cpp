// validate_zone: every rejection names its field.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub {
namespace {

Zone square() {
  Zone z;
  z.id = "room-1";
  z.polygon = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  return z;
}

Zone circle() {
  Zone z;
  z.id = "dock";
  z.shape = Zone::Shape::Circle;
  z.center = {5, 5};
  z.radius_m = 2;
  return z;
}

TEST(ZoneValidation, AcceptsSimplePolygonsBothWindingsAndCircles) {
  EXPECT_EQ(validate_zone(square()), "");
  Zone cw = square();
  cw.polygon = {{0, 0}, {0, 10}, {10, 10}, {10, 0}};
  EXPECT_EQ(validate_zone(cw), "");
  Zone concave = square();
  concave.polygon = {{0, 0}, {10, 0}, {10, 10}, {5, 3}, {0, 10}};
  EXPECT_EQ(validate_zone(concave), "");
  EXPECT_EQ(validate_zone(circle()), "");
}

TEST(ZoneValidation, RejectsTooFewVertices) {
  Zone z = square();
  z.polygon.resize(2);
  EXPECT_EQ(validate_zone(z), "polygon: 2 vertices, at least 3 are needed");
}

TEST(ZoneValidation, RejectsNonFiniteVerticesNamingTheVertex) {
  Zone z = square();
  z.polygon[2].y = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(validate_zone(z), "polygon[2].y: not a finite number");
  z.polygon[2].y = 10;
  z.polygon[1].x = INFINITY;
  EXPECT_EQ(validate_zone(z), "polygon[1].x: not a finite number");
}

TEST(ZoneValidation, RejectsSelfIntersectingPolygonNamingTheEdges) {
  Zone bowtie = square();
  bowtie.polygon = {{0, 0}, {10, 10}, {10, 0}, {0, 10}};
  EXPECT_EQ(validate_zone(bowtie), "polygon: self-intersecting at edges 0 and 2");
  // A vertex touching a non-adjacent edge is an intersection too.
  Zone touching = square();
  touching.polygon = {{0, 0}, {10, 0}, {10, 10}, {5, 0}, {0, 10}};
  EXPECT_NE(validate_zone(touching).find("polygon: self-intersecting"), std::string::npos);
}

TEST(ZoneValidation, RejectsZeroAreaFoldsAndRepeatedVertices) {
  Zone line = square();
  line.polygon = {{0, 0}, {5, 0}, {10, 0}};
  EXPECT_EQ(validate_zone(line).rfind("polygon:", 0), 0u) << validate_zone(line);
  Zone fold = square();
  fold.polygon = {{0, 0}, {10, 0}, {5, 0}, {5, 5}};
  EXPECT_NE(validate_zone(fold).find("overlap"), std::string::npos) << validate_zone(fold);
  Zone closed = square();
  closed.polygon.push_back(closed.polygon.front());
  EXPECT_EQ(validate_zone(closed),
            "polygon: vertices 4 and 0 are the same point (do not repeat the first vertex)");
}

TEST(ZoneValidation, RejectsBadCircles) {
  Zone z = circle();
  z.radius_m = 0;
  EXPECT_EQ(validate_zone(z), "radius_m: must be greater than 0");
  z.radius_m = -1;
  EXPECT_EQ(validate_zone(z), "radius_m: must be greater than 0");
  z.radius_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(validate_zone(z), "radius_m: not a finite number");
  z = circle();
  z.center.x = -INFINITY;
  EXPECT_EQ(validate_zone(z), "center.x: not a finite number");
}

TEST(ZoneValidation, RejectsUnorderedOrNonFiniteZRange) {
  Zone z = square();
  z.z_min = 3;
  z.z_max = 1;
  EXPECT_EQ(validate_zone(z), "z_min: greater than z_max");
  z.z_max = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(validate_zone(z), "z_max: not a finite number");
  z.z_max = 3;
  EXPECT_EQ(validate_zone(z), "");
}

TEST(ZoneValidation, RejectsNegativeOrNonFiniteHysteresis) {
  Zone z = square();
  z.tolerance_m = -0.5;
  EXPECT_EQ(validate_zone(z), "tolerance_m: negative");
  z.tolerance_m = 0.5;
  z.exit_delay_s = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(validate_zone(z), "exit_delay_s: not a finite number");
  z.exit_delay_s = 2;
  z.min_dwell_s = -1;
  EXPECT_EQ(validate_zone(z), "min_dwell_s: negative");
  z.min_dwell_s = 1e12;
  EXPECT_EQ(validate_zone(z), "min_dwell_s: larger than 1e8 s");
}

TEST(ZoneValidation, RejectsEmptyId) {
  Zone z = square();
  z.id.clear();
  EXPECT_EQ(validate_zone(z), "id: empty");
}

}  // namespace
}  // namespace landmarc::hub
