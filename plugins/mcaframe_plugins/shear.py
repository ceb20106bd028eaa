from mcaframe.scenes import Scene
class SimpleShear(Scene):
    name = "simple_shear"
