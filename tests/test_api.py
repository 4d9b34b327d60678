from drogue import api


def test_front_door_names_resolve_and_work_together():
    assert all(hasattr(api, name) for name in api.__all__)
    camera = api.load_camera()
    pitch, yaw = api.pixels_to_angles(camera, api.angles_to_pixels(camera, 24.0, -12.0))
    assert abs(pitch - 24.0) < 1e-8 and abs(yaw + 12.0) < 1e-8
