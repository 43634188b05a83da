"""The observatory sites: one set of coordinates each (issue 14 leftover).

``eascal.arrays`` is the one home of a site's coordinates;
``eascal.physics.magnetic_field`` adds the field at the site but takes the
coordinates from there. Yangbajing was written twice, as 30.11° N, 90.53° E
(arrays) and 30.10° N, 90.52° E (magnetic_field).
"""

from eascal import arrays
from eascal.physics import magnetic_field


def test_yangbajing_one_set_of_coordinates_regression_two_definitions():
    located = magnetic_field.YANGBAJING
    site = arrays.YANGBAJING
    assert (located.latitude_deg, located.longitude_deg, located.altitude_m) == \
        (site.latitude_deg, site.longitude_deg, site.altitude_m)
    # ARGO-YBJ: 30°06′38″ N, 90°31′50″ E, 4300 m a.s.l. (docs/arrays.md), to 0.01°.
    assert (site.latitude_deg, site.longitude_deg, site.altitude_m) == \
        (round(30 + 6 / 60 + 38 / 3600, 2), round(90 + 31 / 60 + 50 / 3600, 2), 4300.0)
    assert located.experiment == "ARGO-YBJ"


def test_haizishan_one_set_of_coordinates():
    located, site = magnetic_field.HAIZISHAN, arrays.HAIZISHAN
    assert (located.name, located.latitude_deg, located.longitude_deg, located.altitude_m) == \
        (site.name, site.latitude_deg, site.longitude_deg, site.altitude_m)
